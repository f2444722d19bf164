//! The other direction: publishing `ConverterMeasurement`s, as a lab bench
//! does (`tlroa bench`, `tlroa demo`, `tlroa replay --republish`).
//!
//! Same keys, topics, payloads and loopback defaults as the monitor's side:
//! Zenoh `tlroa/<id>/measurement` (the same session configuration: Zenoh's
//! file if given, scouting off, explicit endpoints), ROS 2
//! `<ns>/tlroa/measurement` from a node `<ns>/tlroa_bench`.
//!
//! Over Zenoh the feed declares a liveliness token `tlroa/<id>/feed` per
//! converter with its publisher: when the feed ends, or its process dies
//! and its session with it, the token vanishes and the monitor marks the
//! converter stale at once instead of after its silence timeout.

use std::collections::HashMap;

use super::{Config, TransportError};
use crate::wire::{self, ConverterMeasurement};

/// How long a closing feed keeps its liveliness tokens after its last put.
/// Zenoh sends a token's undeclaration ahead of data still queued in its
/// transmission pipeline: without the wait, a monitor heard "the feed is
/// gone" and then the last 0–4 ms of samples, at the end of every `lab.sh`
/// run at 10 kHz.
#[cfg(feature = "zenoh")]
const TOKEN_LINGER: std::time::Duration = std::time::Duration::from_millis(50);

/// How long a closing feed keeps its DDS writer after its last write. A
/// reliable writer repairs a lost datagram only when a reader asks, after
/// the writer's next heartbeat (every 100 ms while a reader is behind);
/// dropped at once, it took its unsent or lost tail with it: 38 of 35,001
/// samples never arrived in one CI run on a loaded machine.
#[cfg(feature = "ros2")]
const DDS_LINGER: std::time::Duration = std::time::Duration::from_millis(300);

/// One converter's Zenoh publisher and its liveliness token.
#[cfg(feature = "zenoh")]
struct ZenohFeed {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// Publishes measurements on every transport `Config` enables.
pub struct Feed {
    #[cfg(feature = "zenoh")]
    zenoh: Option<(zenoh::Session, HashMap<String, ZenohFeed>)>,
    /// Block in peer mode, Drop as a client of a router (see `zenoh_publisher`).
    #[cfg(feature = "zenoh")]
    congestion: zenoh::qos::CongestionControl,
    #[cfg(feature = "ros2")]
    dds: Option<FeedDds>,
    /// Samples the DDS writer refused (its reliable window full) or that
    /// were not offered to it while it was paused.
    dds_refused: u64,
    /// With another transport beside it, DDS is not offered samples until
    /// then after a refusal (see [`Feed::send`]).
    #[cfg(feature = "ros2")]
    dds_paused_until: Option<std::time::Instant>,
    #[cfg(not(feature = "zenoh"))]
    _no_zenoh: HashMap<String, ()>,
}

impl Feed {
    /// Open the transports. Must be called inside a tokio runtime.
    pub async fn open(config: &Config) -> Result<Feed, TransportError> {
        #[cfg(not(feature = "zenoh"))]
        if config.zenoh {
            return Err(TransportError::NotCompiled("zenoh"));
        }
        #[cfg(not(feature = "ros2"))]
        if config.dds {
            return Err(TransportError::NotCompiled("ros2"));
        }
        #[cfg(feature = "zenoh")]
        let (zenoh, congestion) = if config.zenoh {
            let c = super::zenoh::session_config(config)?;
            let congestion = if super::zenoh::session_mode(&c) == "client" {
                zenoh::qos::CongestionControl::Drop
            } else {
                zenoh::qos::CongestionControl::Block
            };
            let session = zenoh::open(c)
                .await
                .map_err(|e| TransportError::Zenoh(format!("open: {e}")))?;
            (Some((session, HashMap::new())), congestion)
        } else {
            (None, zenoh::qos::CongestionControl::Block)
        };
        Ok(Feed {
            #[cfg(feature = "zenoh")]
            zenoh,
            #[cfg(feature = "zenoh")]
            congestion,
            #[cfg(feature = "ros2")]
            dds: if config.dds {
                Some(open_dds(config)?)
            } else {
                None
            },
            dds_refused: 0,
            #[cfg(feature = "ros2")]
            dds_paused_until: None,
            #[cfg(not(feature = "zenoh"))]
            _no_zenoh: HashMap::new(),
        })
    }

    /// Wait until every open transport has a subscriber for `converter_id`'s
    /// measurements, at most `timeout`; returns the transports that still
    /// have none (samples sent before a subscriber matched are lost to it:
    /// DDS discovery takes a few hundred milliseconds).
    pub async fn wait_for_subscribers(
        &mut self,
        converter_id: &str,
        timeout: std::time::Duration,
    ) -> Result<Vec<&'static str>, TransportError> {
        let deadline = tokio::time::Instant::now() + timeout;
        let mut missing = Vec::new();
        #[cfg(feature = "zenoh")]
        if self.zenoh.is_some() {
            let p = self.zenoh_publisher(converter_id).await?;
            loop {
                if p.matching_status().await.is_ok_and(|s| s.matching()) {
                    break;
                }
                if tokio::time::Instant::now() >= deadline {
                    missing.push("zenoh");
                    break;
                }
                tokio::time::sleep(std::time::Duration::from_millis(10)).await;
            }
        }
        #[cfg(feature = "ros2")]
        if let Some(FeedDds {
            node, publisher: p, ..
        }) = &self.dds
        {
            let matched = tokio::time::timeout_at(deadline, p.wait_for_subscription(node)).await;
            if matched.is_err() {
                missing.push("ros2");
            }
        }
        let _ = (converter_id, deadline);
        Ok(missing)
    }

    /// The Zenoh publisher of `converter_id`'s measurements, declared on first use.
    #[cfg(feature = "zenoh")]
    async fn zenoh_publisher(
        &mut self,
        converter_id: &str,
    ) -> Result<&zenoh::pubsub::Publisher<'static>, TransportError> {
        let congestion = self.congestion;
        let Some((session, pubs)) = &mut self.zenoh else {
            return Err(TransportError::Config("zenoh is not open".into()));
        };
        if !super::zenoh::is_key_chunk(converter_id) {
            return Err(TransportError::Config(format!(
                "converter id {converter_id:?} cannot be a Zenoh key chunk"
            )));
        }
        if !pubs.contains_key(converter_id) {
            // Peer to peer, Block, not Drop (the default for puts): a bench
            // streaming faster than the link drains must wait, not lose
            // samples silently; a lost run of them is a gap to the monitor.
            // Through a router, Drop: the router forwards with the sample's
            // own congestion control, and with Block one monitor whose link
            // died silently held the whole stream up for every monitor until
            // its lease expired, and the bench's own session with it
            // (tests/deploy.rs, a link cut); with Drop only the dead link's
            // copies are dropped.
            let p = session
                .declare_publisher(super::zenoh::measurement_key(converter_id))
                .encoding(zenoh::bytes::Encoding::APPLICATION_CDR)
                .congestion_control(congestion)
                .await
                .map_err(|e| TransportError::Zenoh(format!("declare publisher: {e}")))?;
            let token = session
                .liveliness()
                .declare_token(super::zenoh::feed_token_key(converter_id))
                .await
                .map_err(|e| TransportError::Zenoh(format!("declare liveliness token: {e}")))?;
            pubs.insert(
                converter_id.to_owned(),
                ZenohFeed {
                    publisher: p,
                    _token: token,
                },
            );
        }
        Ok(&pubs[converter_id].publisher)
    }

    /// Send one measurement on every open transport.
    pub async fn send(&mut self, m: &ConverterMeasurement) -> Result<(), TransportError> {
        let bytes = wire::encode(m).map_err(|e| TransportError::Config(format!("encode: {e}")))?;
        #[cfg(feature = "zenoh")]
        if self.zenoh.is_some() {
            self.zenoh_publisher(&m.converter_id)
                .await?
                .put(bytes.clone())
                .await
                .map_err(|e| TransportError::Zenoh(format!("put: {e}")))?;
        }
        #[cfg(feature = "ros2")]
        if let Some(FeedDds { publisher: p, .. }) = &self.dds {
            if self
                .dds_paused_until
                .is_some_and(|t| std::time::Instant::now() < t)
            {
                self.dds_refused += 1;
            } else {
                match p.async_publish(m.clone()).await {
                    Ok(()) => self.dds_paused_until = None,
                    // The reliable window is full: a subscriber that was
                    // killed holds it until its lease expires (RustDDS waits
                    // for its acknowledgements), or one fell behind. That
                    // sample is lost on DDS only (counted; the monitor counts
                    // the gap) and the stream goes on: ending the run here
                    // stopped the whole feed when a monitor was restarted.
                    // With Zenoh beside it, DDS is paused for a while, as
                    // every refusal first waits for room (1 ms then, 100 ms
                    // alone) and waiting for a dead reader at every sample
                    // held the Zenoh stream to a crawl.
                    Err(ros2_client::WriteError::WouldBlock { .. }) => {
                        if self.dds_refused == 0 {
                            log::warn!(
                                "ros2/dds: the writer's reliable window is full (a subscriber died or fell behind): samples are lost on DDS until it drains"
                            );
                        }
                        self.dds_refused += 1;
                        // Another transport carries every sample too.
                        #[cfg(feature = "zenoh")]
                        if self.zenoh.is_some() {
                            self.dds_paused_until = Some(std::time::Instant::now() + DDS_PAUSE);
                        }
                    }
                    Err(e) => return Err(TransportError::Ros2(format!("publish: {e:?}"))),
                }
            }
        }
        let _ = bytes;
        Ok(())
    }

    /// Close the sessions (pending puts are flushed). Over Zenoh the
    /// liveliness tokens are kept [`TOKEN_LINGER`] after the last put,
    /// over DDS the writer [`DDS_LINGER`], both lingering at once.
    pub async fn close(self) {
        if self.dds_refused > 0 {
            log::warn!(
                "ros2/dds: {} samples refused by the DDS writer (reliable window full)",
                self.dds_refused
            );
        }
        #[allow(unused_mut)]
        let mut linger = std::time::Duration::ZERO;
        #[cfg(feature = "zenoh")]
        if self
            .zenoh
            .as_ref()
            .is_some_and(|(_, pubs)| !pubs.is_empty())
        {
            linger = linger.max(TOKEN_LINGER);
        }
        #[cfg(feature = "ros2")]
        if self.dds.is_some() {
            linger = linger.max(DDS_LINGER);
        }
        tokio::time::sleep(linger).await;
        #[cfg(feature = "zenoh")]
        if let Some((session, pubs)) = self.zenoh {
            drop(pubs);
            let _ = session.close().await;
        }
        #[cfg(feature = "ros2")]
        if let Some(d) = self.dds {
            drop(d.publisher);
            super::ros2::shut_down(d.node, d.spinner, d.context).await;
        }
    }
}

/// The bench's ROS 2 side: its node, the spinner's task and the context
/// they need, ended in that order ([`super::ros2::shut_down`]).
#[cfg(feature = "ros2")]
struct FeedDds {
    publisher: ros2_client::Publisher<ConverterMeasurement>,
    node: ros2_client::Node,
    spinner: tokio::task::JoinHandle<()>,
    context: ros2_client::Context,
}

/// Samples the DDS writer keeps for sending: 0.4 s at 10 kHz.
#[cfg(feature = "ros2")]
const DDS_HISTORY: usize = 4096;

/// How long DDS is not offered samples after a refusal, when another
/// transport carries them too.
#[cfg(all(feature = "ros2", feature = "zenoh"))]
const DDS_PAUSE: std::time::Duration = std::time::Duration::from_millis(100);

#[cfg(feature = "ros2")]
fn open_dds(config: &Config) -> Result<FeedDds, TransportError> {
    use crate::wire::{Message, PACKAGE};
    use ros2_client::{
        dds::rustdds::DomainParticipantBuilder, Context, MessageTypeName, Name, NodeName,
        QosProfile,
    };
    use std::net::{IpAddr, Ipv4Addr};
    let rerr = |c: &str, e: &dyn std::fmt::Display| TransportError::Ros2(format!("{c}: {e}"));
    let mut builder = DomainParticipantBuilder::new(config.ros_domain_id);
    if config.dds_loopback_only {
        builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    let participant = builder
        .build()
        .map_err(|e| rerr("domain participant", &e))?;
    let context = Context::from_domain_participant(participant).map_err(|e| rerr("context", &e))?;
    let name = NodeName::new(&config.ros_namespace, "tlroa_bench")
        .map_err(|e| TransportError::Config(format!("ROS namespace: {e}")))?;
    let mut node = context
        .new_node(name, super::ros2::node_options())
        .map_err(|e| rerr("node", &e))?;
    let ns = super::ros2::topic_namespace(&config.ros_namespace);
    let topic_name =
        Name::new(&ns, "measurement").map_err(|e| TransportError::Config(format!("topic: {e}")))?;
    // Reliable, and a history deep enough that a burst of samples is sent
    // before it is overwritten: with the default depth of 1 a 10 kHz stream
    // lost most of its samples in the writer (415–4,300 of 35,001 arrived).
    // A full window waits for room: 100 ms when DDS is the only transport
    // (nothing else would carry the sample), 1 ms when Zenoh carries it too.
    let when_full = if config.zenoh {
        ros2_client::qos::WhenFull::Wait(std::time::Duration::from_millis(1))
    } else {
        ros2_client::qos::WhenFull::DEFAULT
    };
    let qos = QosProfile::publisher_default()
        .reliability_reliable(when_full)
        .history(ros2_client::qos::History::KeepLast { depth: DDS_HISTORY });
    let topic = node
        .create_topic(
            &topic_name,
            MessageTypeName::new(PACKAGE, ConverterMeasurement::NAME),
            &qos,
        )
        .map_err(|e| rerr("topic", &e))?;
    let publisher = node
        .create_publisher(&topic, None)
        .map_err(|e| rerr("publisher", &e))?;
    // The spinner keeps the node's view of matched subscribers up to date
    // (for `wait_for_subscribers`) and publishes the ROS graph.
    let spinner = super::ros2::spin(&mut node)?;
    Ok(FeedDds {
        publisher,
        node,
        spinner,
        context,
    })
}
