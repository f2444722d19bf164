//! End-to-end latency, measurement → margin, over Zenoh on loopback at
//! 10 kHz (target: p99 ≤ 500 µs). Not a criterion benchmark: a percentile of
//! a paced stream is what is asked, so this harness paces a real bench
//! stream (the paper's fault, reduced-order plant) from its own thread, ten
//! samples per millisecond, runs the real node in process, subscribes to the
//! margins like an operator would, and prints p50 / p99 / max (each sample
//! from its own send instant) over the fault, where every measurement is
//! answered.
//!
//! Two more figures put it in proportion:
//! - Zenoh's floor: first, the same stream goes through a bare echo (a
//!   subscriber that puts every sample straight back): the same two hops
//!   with no work at all.
//! - The node's own share: its residence time, from the receive callback to
//!   the margin handed back to Zenoh ([`tlroa::node::NodeReport::residence`]).
//!
//! `TLROA_LATENCY_WORST=1` lists the slowest samples.
//!
//!     cargo bench --no-default-features --features zenoh --bench latency -- --bench

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tlroa::bench::{Scenario, Simulation};
use tlroa::model::Settings;
use tlroa::monitor::MonitorConfig;
use tlroa::node::{self, NodeOptions};
use tlroa::transport::{self, zenoh as zt};
use tlroa::wire::{self, ConverterMeasurement, StabilityMargin};
use zenoh::Wait;

const PORT: u16 = 17447;
const RATE_HZ: f64 = 10_000.0;

fn main() {
    // `cargo test --all-targets` runs this too (without `--bench`): then a
    // short smoke run that only checks that every fault sample is answered.
    let measuring = std::env::args().any(|a| a == "--bench");
    let endpoint = format!("tcp/127.0.0.1:{PORT}");
    let settings = Settings::preset("paper-eq19").unwrap();
    let scenario = Scenario::from_toml_str(
        &format!("converter_id = \"lat\"\nduration_s = {}\noutput_rate_hz = 10000\n[system]\npreset = \"paper-eq19\"\n[[fault]]\ninception_s = 0.2\nclearing_s = {}\nramp_ka_per_s = 28.4\n[plant]\nkind = \"reduced-order\"\n",
            if measuring { 1.6 } else { 0.4 },
            if measuring { 0.5 } else { 0.3 },
        ),
    )
    .unwrap();
    let samples: Vec<_> = Simulation::new(&scenario)
        .unwrap()
        .map(|r| r.unwrap().sample.to_measurement())
        .collect();

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let opts = NodeOptions {
        settings,
        monitor: MonitorConfig::default(),
        farm: None,
        transport: transport::Config::zenoh_only(vec![endpoint.clone()], vec![]),
        cache_dir: None,
        observer_queue: 1 << 16,
        partial_table_after: node::PARTIAL_TABLE_AFTER,
    };
    let node = rt.spawn(node::run(
        opts,
        None,
        move |l: &str| {
            if l.contains("table ready") || l.contains("from the cache") {
                let _ = ready_tx.send(());
            }
        },
        async move {
            let _ = stop_rx.await;
        },
    ));
    ready_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the node's table");

    // Zenoh's floor: a bare echo on its own port.
    let echo_ep = format!("tcp/127.0.0.1:{}", PORT + 1);
    let echo_cfg = transport::Config::zenoh_only(vec![echo_ep.clone()], vec![]);
    let echo_session = zenoh::open(zt::session_config(&echo_cfg).unwrap())
        .wait()
        .unwrap();
    let echo_pub = echo_session.declare_publisher("floor/pong").wait().unwrap();
    let _echo_sub = echo_session
        .declare_subscriber("floor/ping")
        .callback(move |s| {
            let _ = echo_pub.put(s.payload().clone()).wait();
        })
        .wait()
        .unwrap();

    let client_cfg = transport::Config::zenoh_only(vec![], vec![endpoint, echo_ep]);
    let session = zenoh::open(zt::session_config(&client_cfg).unwrap())
        .wait()
        .unwrap();
    let index = |stamp_s: f64| (stamp_s * RATE_HZ).round() as u64;
    let echoed: Arc<Mutex<HashMap<u64, Instant>>> = Arc::default();
    let echo_sink = Arc::clone(&echoed);
    let _pong = session
        .declare_subscriber("floor/pong")
        .callback(move |s| {
            let now = Instant::now();
            if let Ok(m) =
                wire::decode::<tlroa::wire::ConverterMeasurement>(&s.payload().to_bytes())
            {
                echo_sink
                    .lock()
                    .unwrap()
                    .insert(index(m.stamp.as_secs_f64()), now);
            }
        })
        .wait()
        .unwrap();
    let received: Arc<Mutex<HashMap<u64, (Instant, u8)>>> = Arc::default();
    let sink = Arc::clone(&received);
    let _sub = session
        .declare_subscriber(zt::stability_margin_key("lat"))
        .callback(move |s| {
            let now = Instant::now();
            if let Ok(m) = wire::decode::<StabilityMargin>(&s.payload().to_bytes()) {
                sink.lock()
                    .unwrap()
                    .insert(index(m.stamp.as_secs_f64()), (now, m.phase));
            }
        })
        .wait()
        .unwrap();
    let ping = session.declare_publisher("floor/ping").wait().unwrap();
    let publisher = session
        .declare_publisher(zt::measurement_key("lat"))
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));

    let floor_sent = paced(&samples, &ping);
    std::thread::sleep(Duration::from_millis(300));
    let (sent, behind) = {
        let start = Instant::now();
        let sent = paced(&samples, &publisher);
        let behind = sent.last().map_or(Duration::ZERO, |last| {
            last.saturating_duration_since(
                start + Duration::from_secs_f64(samples.len() as f64 / RATE_HZ),
            )
        });
        (sent, behind)
    };
    std::thread::sleep(Duration::from_millis(500));
    let _ = stop_tx.send(());
    let report = rt.block_on(node).unwrap().unwrap();

    let got = received.lock().unwrap();
    // Latency [µs] of every sample answered in the fault phase, by index.
    let fault: Vec<(u64, f64)> = got
        .iter()
        .filter(|(_, (_, phase))| *phase == StabilityMargin::PHASE_FAULT)
        .filter_map(|(&k, (t, _))| {
            sent.get(k as usize)
                .map(|s| (k, (*t - *s).as_secs_f64() * 1e6))
        })
        .collect();
    if !measuring {
        assert!(
            !fault.is_empty() && report.transport.inbound_dropped == 0,
            "smoke run: no margins"
        );
        println!("latency smoke run: {} fault samples answered (run `cargo bench --bench latency -- --bench` to measure)", fault.len());
        return;
    }
    if std::env::var_os("TLROA_LATENCY_WORST").is_some() {
        let mut worst = fault.clone();
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        println!(
            "  worst samples (index, µs): {:?}",
            &worst[..worst.len().min(40)]
        );
    }
    // The floor over the same sample indices.
    let echoed = echoed.lock().unwrap();
    let floor: Vec<f64> = fault
        .iter()
        .filter_map(|(k, _)| {
            let t = echoed.get(k)?;
            Some((*t - floor_sent[*k as usize]).as_secs_f64() * 1e6)
        })
        .collect();
    let node = Percentiles::of(fault.iter().map(|(_, l)| *l).collect());
    let floor = Percentiles::of(floor);
    println!(
        "latency measurement → StabilityMargin over Zenoh (loopback, {RATE_HZ} Hz, {} fault-phase samples answered of {} sent in total):",
        node.n,
        samples.len()
    );
    println!(
        "  through the node:  {node} (target p99 ≤ 500 µs: {})",
        if node.p99 <= 500.0 { "met" } else { "NOT met" }
    );
    println!("  Zenoh's floor, the same stream through a bare echo (two hops, no work): {floor}");
    let r = report.residence;
    println!(
        "  inside the node, received → margin sent ({} margins): p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {} found their window prediction late",
        r.count, r.p50_us, r.p99_us, r.max_us, report.windows_late
    );
    println!(
        "  publisher finished {:.1} ms behind schedule; node: {} measurements, {} dropped inbound, {} dropped outbound",
        behind.as_secs_f64() * 1e3,
        report.measurements,
        report.transport.inbound_dropped,
        report.transport.outbound_dropped
    );
}

/// Sends `samples` at [`RATE_HZ`]: sleeps to each millisecond and sends its
/// ten samples (a spin-wait would take one of two cores from the node).
/// Returns each sample's send instant.
fn paced(samples: &[ConverterMeasurement], publisher: &zenoh::pubsub::Publisher) -> Vec<Instant> {
    let period = Duration::from_secs_f64(1.0 / RATE_HZ);
    let mut sent = Vec::with_capacity(samples.len());
    let start = Instant::now();
    for (k, m) in samples.iter().enumerate() {
        if k % 10 == 0 {
            let due = start + period * k as u32;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let bytes = wire::encode(m).unwrap();
        sent.push(Instant::now());
        publisher.put(bytes).wait().unwrap();
    }
    sent
}

/// p50 / p99 / max of a latency sample [µs].
struct Percentiles {
    n: usize,
    p50: f64,
    p99: f64,
    max: f64,
}

impl Percentiles {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            v.get(((v.len() as f64 - 1.0) * p).round() as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        Percentiles {
            n: v.len(),
            p50: q(0.5),
            p99: q(0.99),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

impl std::fmt::Display for Percentiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
            self.p50, self.p99, self.max
        )
    }
}
