# Every converter of one monitor at a glance: 10 Hz in normal operation, at
# least 100 Hz while any converter is in a fault.

builtin_interfaces/Time stamp   # the newest measurement stamp behind it
uint32 in_fault                 # converters in FAULT
uint32 lost_sync                # converters in LOST_SYNC
uint32 stale                    # converters whose data is stale
uint32 not_known                # converters with no table yet (DATA_NOT_KNOWN)
ConverterSummary[] converters   # sorted by converter_id
