//! ROS 2 over DDS (ros2-client on RustDDS): node `<ns>/tlroa_monitor`.
//!
//! | topic                         | direction | type                                  | QoS                                   |
//! |-------------------------------|-----------|---------------------------------------|---------------------------------------|
//! | `<ns>/tlroa/measurement`      | in        | `tlroa_msgs/msg/ConverterMeasurement` | best effort (matches any writer)      |
//! | `<ns>/tlroa/stability_margin` | out       | `tlroa_msgs/msg/StabilityMargin`      | reliable, volatile, keep last 16      |
//! | `<ns>/tlroa/clearing_windows` | out       | `tlroa_msgs/msg/ClearingWindows`      | reliable, volatile, keep last 64      |
//! | `<ns>/tlroa/boundary`         | out       | `tlroa_msgs/msg/TlroaBoundary`        | reliable, transient local, keep last 256 |
//!
//! DDS type names are rosidl's (`tlroa_msgs::msg::dds_::StabilityMargin_`),
//! topic names get the `rt` prefix, so ROS 2 tools see the types by name.
//! The boundary's history keeps the latest 256 boundaries for late joiners
//! (converters × ramp rates).
//!
//! Loopback by default: the DomainParticipant is restricted to 127.0.0.1
//! (`with_only_networks`). DDS discovery is multicast, so the tests run in a
//! private network namespace (`launch-scripts/netns-run.sh`).

use std::{
    net::{IpAddr, Ipv4Addr},
    sync::{atomic::Ordering, Arc},
};

use futures::StreamExt;
use ros2_client::{
    dds::rustdds::DomainParticipantBuilder,
    qos::{Durability, History, WhenFull},
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
};

use super::{Config, InboundSink, Outbound, OutboundRx, Stats, TransportError};
use crate::wire::{
    ClearingWindows, ConverterMeasurement, Message, StabilityMargin, TlroaBoundary, PACKAGE,
};

/// The transport's name in [`super::Inbound::Undecodable`].
pub const NAME: &str = "ros2";
/// The node's base name.
pub const NODE_NAME: &str = "tlroa_monitor";

fn rerr(context: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::Ros2(format!("{context}: {e}"))
}

/// Absolute topic namespace `<ns>/tlroa` for a node namespace `ns`.
pub fn topic_namespace(ros_namespace: &str) -> String {
    format!("{}/tlroa", ros_namespace.trim_end_matches('/'))
}

/// Full ROS name of one of our topics, e.g. `/tlroa/measurement`.
pub fn topic_name(ros_namespace: &str, base: &str) -> String {
    format!("{}/{base}", topic_namespace(ros_namespace))
}

fn qos_reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .history(History::KeepLast { depth })
}

struct Outputs {
    margin: Publisher<StabilityMargin>,
    windows: Publisher<ClearingWindows>,
    boundary: Publisher<TlroaBoundary>,
}

pub(crate) fn start(
    config: &Config,
    sink: InboundSink,
    rx: OutboundRx,
    stats: Arc<Stats>,
) -> Result<tokio::task::JoinHandle<()>, TransportError> {
    let mut builder = DomainParticipantBuilder::new(config.ros_domain_id);
    if config.dds_loopback_only {
        builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    let participant = builder.build().map_err(|e| rerr("domain participant", e))?;
    let context = Context::from_domain_participant(participant).map_err(|e| rerr("context", e))?;
    let node_name = NodeName::new(&config.ros_namespace, NODE_NAME).map_err(|e| {
        TransportError::Config(format!("ROS namespace {:?}: {e}", config.ros_namespace))
    })?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| rerr("node", e))?;

    let ns = topic_namespace(&config.ros_namespace);
    let topic = |base: &str, type_name: &str, qos: &QosProfile| {
        let name = Name::new(&ns, base)
            .map_err(|e| TransportError::Config(format!("topic {ns}/{base}: {e}")))?;
        node.create_topic(&name, MessageTypeName::new(PACKAGE, type_name), qos)
            .map_err(|e| rerr(&format!("topic {ns}/{base}"), e))
    };
    // Best effort matches any writer; a deep history rides out a busy
    // machine at 10 kHz (64 samples = 6.4 ms lost measurements under load).
    let sub_qos = QosProfile::subscription_default().history(History::KeepLast { depth: 4096 });
    let margin_qos = qos_reliable(16);
    let windows_qos = qos_reliable(64);
    let boundary_qos = qos_reliable(256).durability(Durability::TransientLocal);
    let t_in = topic("measurement", ConverterMeasurement::NAME, &sub_qos)?;
    let t_margin = topic("stability_margin", StabilityMargin::NAME, &margin_qos)?;
    let t_windows = topic("clearing_windows", ClearingWindows::NAME, &windows_qos)?;
    let t_boundary = topic("boundary", TlroaBoundary::NAME, &boundary_qos)?;

    let subscription = node
        .create_subscription::<ConverterMeasurement>(&t_in, None)
        .map_err(|e| rerr("subscription", e))?;
    let outputs = Outputs {
        margin: node
            .create_publisher(&t_margin, None)
            .map_err(|e| rerr("publisher stability_margin", e))?,
        windows: node
            .create_publisher(&t_windows, None)
            .map_err(|e| rerr("publisher clearing_windows", e))?,
        boundary: node
            .create_publisher(&t_boundary, None)
            .map_err(|e| rerr("publisher boundary", e))?,
    };
    // The spinner publishes the ROS graph (ros_discovery_info); it ends when
    // the node is dropped.
    let spinner = node.spinner().map_err(|e| rerr("spinner", e))?;
    tokio::spawn(async move {
        if let Err(e) = spinner.spin().await {
            log::warn!("ros2: spinner: {e}");
        }
    });

    Ok(tokio::spawn(run(
        context,
        node,
        subscription,
        outputs,
        sink,
        rx,
        stats,
    )))
}

async fn run(
    context: Context,
    node: Node,
    subscription: ros2_client::Subscription<ConverterMeasurement>,
    outputs: Outputs,
    sink: InboundSink,
    mut rx: OutboundRx,
    stats: Arc<Stats>,
) {
    let mut inbound = std::pin::pin!(subscription.async_stream());
    loop {
        tokio::select! {
            item = inbound.next() => match item {
                Some(Ok((m, _info))) => sink.deliver(Ok(m), NAME),
                Some(Err(e)) => sink.deliver(Err(e.to_string()), NAME),
                None => break,
            },
            out = rx.recv() => match out {
                Some(msg) => {
                    // Clones off the hot path; the Arc is shared with Zenoh.
                    let result = match &*msg {
                        Outbound::Margin(m) => outputs.margin.async_publish(m.clone()).await.map_err(|e| e.to_string()),
                        Outbound::Windows(w) => outputs.windows.async_publish(w.clone()).await.map_err(|e| e.to_string()),
                        Outbound::Boundary(b) => outputs.boundary.async_publish(b.clone()).await.map_err(|e| e.to_string()),
                    };
                    if let Err(e) = result {
                        stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
                        log::warn!("ros2: publish: {e}");
                    }
                }
                None => break,
            },
        }
    }
    drop(outputs);
    drop(node);
    drop(context);
}
