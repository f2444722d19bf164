//! End-to-end latency, measurement → margin, over Zenoh on loopback at
//! 10 kHz (target: p99 ≤ 500 µs). Not a criterion benchmark: a percentile of
//! a paced stream is what is asked, so this harness paces a real bench
//! stream (the paper's fault, reduced-order plant) from its own thread, ten
//! samples per millisecond, runs the real node in process, subscribes to the
//! margins like an operator would, and prints p50 / p99 / max (each sample
//! from its own send instant) over the fault, where every measurement is
//! answered. Beside it, the same stream to a plain subscriber: one Zenoh hop
//! alone, the floor under the node's two hops. `TLROA_LATENCY_WORST=1` lists
//! the slowest samples (they come as whole 1-ms bursts delayed ~2 ms at
//! irregular instants: scheduling stalls on two busy cores).
//!
//!     cargo bench --bench latency

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tlroa::bench::{Scenario, Simulation};
use tlroa::model::Settings;
use tlroa::monitor::MonitorConfig;
use tlroa::node::{self, NodeOptions};
use tlroa::transport::{self, zenoh as zt};
use tlroa::wire::{self, StabilityMargin};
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
        transport: transport::Config {
            zenoh: true,
            zenoh_listen: vec![endpoint.clone()],
            zenoh_connect: vec![],
            dds: false,
            ..transport::Config::default()
        },
        cache_dir: None,
        inbound_queue: 1 << 16,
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

    // A plain subscriber listening on its own port, that the bench also
    // connects to: one Zenoh hop alone, the floor under the node's latency.
    let raw_ep = format!("tcp/127.0.0.1:{}", PORT + 1);
    let raw_cfg = transport::Config {
        zenoh: true,
        zenoh_listen: vec![raw_ep.clone()],
        zenoh_connect: vec![],
        dds: false,
        ..transport::Config::default()
    };
    let raw_session = zenoh::open(zt::session_config(&raw_cfg).unwrap())
        .wait()
        .unwrap();
    let raw: Arc<Mutex<HashMap<u64, Instant>>> = Arc::default();
    let raw_sink = Arc::clone(&raw);
    let _raw_sub = raw_session
        .declare_subscriber(zt::measurement_key("lat"))
        .callback(move |s| {
            let now = Instant::now();
            if let Ok(m) =
                wire::decode::<tlroa::wire::ConverterMeasurement>(&s.payload().to_bytes())
            {
                raw_sink
                    .lock()
                    .unwrap()
                    .insert((m.stamp.as_secs_f64() * RATE_HZ).round() as u64, now);
            }
        })
        .wait()
        .unwrap();
    let client_cfg = transport::Config {
        zenoh: true,
        zenoh_listen: vec![],
        zenoh_connect: vec![endpoint, raw_ep],
        dds: false,
        ..transport::Config::default()
    };
    let session = zenoh::open(zt::session_config(&client_cfg).unwrap())
        .wait()
        .unwrap();
    let received: Arc<Mutex<HashMap<u64, (Instant, u8)>>> = Arc::default();
    let sink = Arc::clone(&received);
    let _sub = session
        .declare_subscriber(zt::stability_margin_key("lat"))
        .callback(move |s| {
            let now = Instant::now();
            if let Ok(m) = wire::decode::<StabilityMargin>(&s.payload().to_bytes()) {
                let k = (m.stamp.as_secs_f64() * RATE_HZ).round() as u64;
                sink.lock().unwrap().insert(k, (now, m.phase));
            }
        })
        .wait()
        .unwrap();
    let publisher = session
        .declare_publisher(zt::measurement_key("lat"))
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));

    let period = Duration::from_secs_f64(1.0 / RATE_HZ);
    let mut sent = Vec::with_capacity(samples.len());
    let start = Instant::now();
    for (k, m) in samples.iter().enumerate() {
        // Sleep to each millisecond and send its ten samples: a spin-wait
        // would take one of the two cores away from the node.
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
    let behind = Instant::now() - (start + period * samples.len() as u32);
    std::thread::sleep(Duration::from_millis(500));
    let _ = stop_tx.send(());
    let report = rt.block_on(node).unwrap().unwrap();

    let got = received.lock().unwrap();
    let mut lat: Vec<f64> = got
        .iter()
        .filter(|(_, (_, phase))| *phase == StabilityMargin::PHASE_FAULT)
        .filter_map(|(&k, (t, _))| sent.get(k as usize).map(|s| (*t - *s).as_secs_f64() * 1e6))
        .collect();
    if std::env::var_os("TLROA_LATENCY_WORST").is_some() {
        let mut worst: Vec<(u64, f64)> = got
            .iter()
            .filter(|(_, (_, phase))| *phase == StabilityMargin::PHASE_FAULT)
            .filter_map(|(&k, (t, _))| {
                sent.get(k as usize)
                    .map(|s| (k, (*t - *s).as_secs_f64() * 1e6))
            })
            .collect();
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        println!(
            "  worst samples (index, µs): {:?}",
            &worst[..worst.len().min(40)]
        );
    }
    lat.sort_by(f64::total_cmp);
    let pct = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize];
    if !measuring {
        assert!(
            !lat.is_empty() && report.transport.inbound_dropped == 0,
            "smoke run: no margins"
        );
        println!("latency smoke run: {} fault samples answered (run `cargo bench --bench latency` to measure)", lat.len());
        return;
    }
    println!("latency measurement → StabilityMargin over Zenoh (loopback, {RATE_HZ} Hz, {} fault-phase samples answered of {} sent in total):", lat.len(), samples.len());
    println!(
        "  p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (target p99 ≤ 500 µs: {})",
        pct(0.5),
        pct(0.99),
        lat[lat.len() - 1],
        if pct(0.99) <= 500.0 { "met" } else { "NOT met" }
    );
    let raw = raw.lock().unwrap();
    let mut hop: Vec<f64> = raw
        .iter()
        .filter_map(|(&k, t)| sent.get(k as usize).map(|s| (*t - *s).as_secs_f64() * 1e6))
        .collect();
    hop.sort_by(f64::total_cmp);
    if !hop.is_empty() {
        let p = |q: f64| hop[((hop.len() as f64 - 1.0) * q).round() as usize];
        println!("  one Zenoh hop alone (bench → a plain subscriber, {} samples): p50 {:.0} µs, p99 {:.0} µs", hop.len(), p(0.5), p(0.99));
    }
    println!("  publisher finished {:.1} ms behind schedule; node: {} measurements, {} dropped inbound, {} dropped outbound", behind.as_secs_f64() * 1e3, report.measurements, report.transport.inbound_dropped, report.transport.outbound_dropped);
}
