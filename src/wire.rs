//! Wire types of `msgs/` (tlroa_msgs) and their CDR encoding.
