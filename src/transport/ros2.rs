//! ROS 2 over DDS (ros2-client on RustDDS): node `<ns>/tlroa_monitor`.
//!
//! | topic                         | direction | type                                  | QoS                                   |
//! |-------------------------------|-----------|---------------------------------------|---------------------------------------|
//! | `<ns>/tlroa/measurement`      | in        | `tlroa_msgs/msg/ConverterMeasurement` | reliable (or best effort: `dds_best_effort`), keep last 16384 |
//! | `<ns>/tlroa/stability_margin` | out       | `tlroa_msgs/msg/StabilityMargin`      | reliable, volatile, keep last 64; a full send window drops (counted) |
//! | `<ns>/tlroa/clearing_windows` | out       | `tlroa_msgs/msg/ClearingWindows`      | reliable, volatile, keep last 64; waits       |
//! | `<ns>/tlroa/boundary`         | out       | `tlroa_msgs/msg/TlroaBoundary`        | reliable, transient local, keep last 256; waits |
//! | `<ns>/tlroa/farm_summary`     | out       | `tlroa_msgs/msg/FarmSummary`          | reliable, volatile, keep last 64; waits       |
//!
//! Three tasks, so that nothing one waits for holds another up: the reader
//! does nothing but hand measurements on (a reader that also published
//! stopped reading whenever a reliable write waited for a slow subscriber,
//! and its history overflowed); margins go out from a task of their own and
//! are dropped, counted, when a slow reliable subscriber has filled the send
//! window (a late margin is worth nothing); windows and boundaries, where a
//! loss is worse, wait for room on a third.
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

use tokio::sync::mpsc;

use super::{Config, InboundSink, Lane, Outbound, Source, Stats, TransportError};
use crate::wire::{
    ClearingWindows, ConverterMeasurement, FarmSummary, Message, StabilityMargin, TlroaBoundary,
    PACKAGE,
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

fn qos_reliable(depth: usize, when_full: WhenFull) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(when_full)
        .history(History::KeepLast { depth })
}

/// The outbound side: a queue per writer task.
pub(crate) struct Ros2Lane {
    margins: mpsc::Sender<Arc<Outbound>>,
    others: mpsc::Sender<Arc<Outbound>>,
}

impl Lane for Ros2Lane {
    fn name(&self) -> &'static str {
        NAME
    }

    fn send(&self, msg: &Arc<Outbound>, stats: &Stats) {
        let queue = match **msg {
            Outbound::Margin(_) => &self.margins,
            _ => &self.others,
        };
        if queue.try_send(Arc::clone(msg)).is_err() {
            stats.lost(Source::Ros2, msg);
            log::trace!("ros2: outbound queue full, dropped");
        }
    }
}

pub(crate) fn start(
    config: &Config,
    sink: InboundSink,
    stats: Arc<Stats>,
) -> Result<(Ros2Lane, tokio::task::JoinHandle<()>), TransportError> {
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
        .new_node(node_name, node_options())
        .map_err(|e| rerr("node", e))?;

    let ns = topic_namespace(&config.ros_namespace);
    let topic = |base: &str, type_name: &str, qos: &QosProfile| {
        let name = Name::new(&ns, base)
            .map_err(|e| TransportError::Config(format!("topic {ns}/{base}: {e}")))?;
        node.create_topic(&name, MessageTypeName::new(PACKAGE, type_name), qos)
            .map_err(|e| rerr(&format!("topic {ns}/{base}"), e))
    };
    // Reliable: a sample lost on the way (a busy machine's full socket
    // buffer) is sent again; best effort under load lost 2.5 % of a 10 kHz
    // stream. Best effort on request, to hear best-effort writers. A deep
    // history rides out a reader task that a busy machine does not schedule
    // for a while (1.6 s at 10 kHz: under a CPU hog on both cores the
    // reader fell 0.43 s behind, and a 4096-deep history lost 7 %).
    let mut sub_qos =
        QosProfile::subscription_default().history(History::KeepLast { depth: 16384 });
    if !config.dds_best_effort {
        sub_qos = sub_qos.reliability_reliable(WhenFull::DEFAULT);
    }
    let margin_qos = qos_reliable(64, WhenFull::Fail);
    let windows_qos = qos_reliable(64, WhenFull::DEFAULT);
    let boundary_qos = qos_reliable(256, WhenFull::DEFAULT).durability(Durability::TransientLocal);
    let t_in = topic("measurement", ConverterMeasurement::NAME, &sub_qos)?;
    let t_margin = topic("stability_margin", StabilityMargin::NAME, &margin_qos)?;
    let t_windows = topic("clearing_windows", ClearingWindows::NAME, &windows_qos)?;
    let t_boundary = topic("boundary", TlroaBoundary::NAME, &boundary_qos)?;
    let t_summary = topic("farm_summary", FarmSummary::NAME, &windows_qos)?;

    let subscription = node
        .create_subscription::<ConverterMeasurement>(&t_in, None)
        .map_err(|e| rerr("subscription", e))?;
    let margin = node
        .create_publisher::<StabilityMargin>(&t_margin, None)
        .map_err(|e| rerr("publisher stability_margin", e))?;
    let windows = node
        .create_publisher::<ClearingWindows>(&t_windows, None)
        .map_err(|e| rerr("publisher clearing_windows", e))?;
    let boundary = node
        .create_publisher::<TlroaBoundary>(&t_boundary, None)
        .map_err(|e| rerr("publisher boundary", e))?;
    let summary = node
        .create_publisher::<FarmSummary>(&t_summary, None)
        .map_err(|e| rerr("publisher farm_summary", e))?;
    // The spinner publishes the ROS graph (ros_discovery_info); it ends when
    // the node is dropped.
    let spinner = spin(&mut node)?;

    let (margins_tx, margins_rx) = mpsc::channel(config.queue_len);
    let (others_tx, others_rx) = mpsc::channel(config.queue_len);
    let (stop_reading, stopped) = tokio::sync::oneshot::channel();
    let reader = tokio::spawn(read(subscription, sink, stopped));
    let margin_task = tokio::spawn(write_margins(margin, margins_rx, Arc::clone(&stats)));
    let others_task = tokio::spawn(write_others(windows, boundary, summary, others_rx, stats));
    let task = tokio::spawn(async move {
        // Both queues closed (the lane dropped): the writers have sent
        // everything; then the reader stops and the node goes, in that order.
        let _ = margin_task.await;
        let _ = others_task.await;
        let _ = stop_reading.send(());
        let _ = reader.await;
        shut_down(node, spinner, context).await;
    });
    let lane = Ros2Lane {
        margins: margins_tx,
        others: others_tx,
    };
    Ok((lane, task))
}

/// The node's options: no rosout, no parameter services (the node has no
/// ROS parameters; each service is a reader and a writer more to discover
/// and to tear down).
pub(crate) fn node_options() -> NodeOptions {
    NodeOptions::new()
        .enable_rosout(false)
        .start_parameter_services(false)
}

/// Start the node's spinner on a task (it publishes the ROS graph and keeps
/// the node's view of matched readers and writers).
pub(crate) fn spin(node: &mut Node) -> Result<tokio::task::JoinHandle<()>, TransportError> {
    let spinner = node.spinner().map_err(|e| rerr("spinner", e))?;
    Ok(tokio::spawn(async move {
        if let Err(e) = spinner.spin().await {
            log::warn!("ros2: spinner: {e}");
        }
    }))
}

/// End a node in the one order RustDDS takes without complaint: the node
/// (which tells its spinner to stop), then the spinner, then the context
/// with the DomainParticipant. Every DataWriter deregisters itself from
/// the participant's event loop when it is dropped; the spinner holds a
/// context and a writer of its own (parameter events), so when the
/// spinner went last its context took the participant, and with it the
/// event loop, before that writer: "Cannot remove Writer GUID …" on
/// stderr, once per writer still alive.
pub(crate) async fn shut_down(node: Node, spinner: tokio::task::JoinHandle<()>, context: Context) {
    drop(node);
    let _ = spinner.await;
    drop(context);
}

/// Measurements in, and nothing else.
async fn read(
    subscription: ros2_client::Subscription<ConverterMeasurement>,
    sink: InboundSink,
    mut stop: tokio::sync::oneshot::Receiver<()>,
) {
    let mut inbound = std::pin::pin!(subscription.async_stream());
    loop {
        tokio::select! {
            item = inbound.next() => match item {
                Some(Ok((m, _info))) => sink.deliver(Ok(m), Source::Ros2),
                Some(Err(e)) => sink.deliver(Err(e.to_string()), Source::Ros2),
                None => break,
            },
            _ = &mut stop => break,
        }
    }
}

/// Margins out; a full send window (a slow reliable subscriber) drops one.
async fn write_margins(
    publisher: Publisher<StabilityMargin>,
    mut rx: mpsc::Receiver<Arc<Outbound>>,
    stats: Arc<Stats>,
) {
    while let Some(msg) = rx.recv().await {
        let Outbound::Margin(m) = &*msg else { continue };
        match publisher.publish(m.clone()) {
            Ok(()) => {}
            Err(ros2_client::WriteError::WouldBlock { .. }) => stats.lost(Source::Ros2, &msg),
            Err(e) => {
                stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
                log::warn!("ros2: publish stability_margin: {e}");
            }
        }
    }
}

/// `None` for a write that found no room (a loss), else the error.
fn failure<D>(e: ros2_client::WriteError<D>) -> Option<String> {
    match e {
        ros2_client::WriteError::WouldBlock { .. } => None,
        other => Some(other.to_string()),
    }
}

/// Windows, boundaries and farm summaries out; each waits for room in the
/// send window.
async fn write_others(
    windows: Publisher<ClearingWindows>,
    boundary: Publisher<TlroaBoundary>,
    summary: Publisher<FarmSummary>,
    mut rx: mpsc::Receiver<Arc<Outbound>>,
    stats: Arc<Stats>,
) {
    while let Some(msg) = rx.recv().await {
        // Clones off the hot path; the Arc is shared with Zenoh.
        let result = match &*msg {
            Outbound::Windows(w) => windows.async_publish(w.clone()).await.map_err(failure),
            Outbound::Boundary(b) => boundary.async_publish(b.clone()).await.map_err(failure),
            Outbound::Summary(s) => summary.async_publish(s.clone()).await.map_err(failure),
            Outbound::Margin(_) => continue,
        };
        match result {
            Ok(()) => {}
            Err(None) => stats.lost(Source::Ros2, &msg),
            Err(Some(e)) => {
                stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
                log::warn!("ros2: publish: {e}");
            }
        }
    }
}
