//! Across machines: a real Zenoh router (zenohd 1.10.2, the same Zenoh as
//! ours), monitors and benches as its clients, sharding, liveliness, hot
//! standby, and the secure router of `launch-scripts/deploy/` (TLS with
//! mutual authentication, user/password, access control), each refusal
//! beside the legitimate path.
//!
//! Everything runs inside a private network namespace (only `lo`): zenohd
//! listens on 127.0.0.1, every session is a client of it or of nothing, and
//! multicast scouting is off everywhere. Busy 2-core machines: waits have
//! generous time-outs; the only timing asserted is the point of a test
//! (stale at once, takeover), with its bound stated.

#![cfg(feature = "zenoh")]

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use common::in_private_netns;
use serde_json::Value;
use tlroa::wire::{self, DataStatus, Phase, StabilityMargin, TlroaBoundary};

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// One of these tests at a time: each runs a router, monitors and benches.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// The router installed before entering the namespace (the registry is
/// reachable only outside), then the namespace.
fn isolated(name: &str) -> bool {
    if std::env::var("TLROA_NETNS").as_deref() != Ok("1") {
        let _ = common::zenohd();
    }
    in_private_netns(name)
}

fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("deploy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// A port free on 127.0.0.1 now (the namespace is ours: nobody takes it).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// A child process whose stderr lines arrive on `lines` (and are echoed).
struct Proc {
    name: String,
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Proc {
    fn spawn(name: &str, mut cmd: Command) -> Proc {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        let stderr = child.stderr.take().expect("stderr");
        let (tx, lines) = mpsc::channel();
        let tag = name.to_string();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                eprintln!("{tag}: {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Proc {
            name: name.into(),
            child,
            lines,
            seen: Vec::new(),
        }
    }

    fn wait_for(&mut self, what: &str, timeout: Duration) -> String {
        let end = Instant::now() + timeout;
        if let Some(l) = self.seen.iter().find(|l| l.contains(what)) {
            return l.clone();
        }
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(what) {
                        return l;
                    }
                }
                Err(_) => break,
            }
        }
        panic!(
            "no {what:?} from {} within {timeout:?}: {:#?}",
            self.name, self.seen
        );
    }

    /// A monitor: until its table is in use.
    fn wait_ready(&mut self) {
        let end = Instant::now() + Duration::from_secs(180);
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let l = self.wait_for("TLRoA table", left);
            assert!(!l.contains("failed"), "{l}");
            if l.contains("ready") || l.contains("from the cache") {
                return;
            }
            self.seen.retain(|s| s != &l);
        }
    }

    fn drain(&mut self) {
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
            self.seen.push(l);
        }
    }

    /// A monitor: SIGTERM, then its JSON report.
    fn stop_monitor(mut self) -> (Value, Vec<String>) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let status = self.wait_exit(Duration::from_secs(30));
        let mut stdout = String::new();
        if let Some(mut out) = self.child.stdout.take() {
            use std::io::Read;
            let _ = out.read_to_string(&mut stdout);
        }
        assert!(status.success(), "{}: {status:?}\n{stdout}", self.name);
        let report = stdout
            .lines()
            .find_map(|l| serde_json::from_str::<Value>(l).ok())
            .unwrap_or_else(|| panic!("no JSON report from {}: {stdout}", self.name));
        eprintln!("{} report: {report}", self.name);
        (report, std::mem::take(&mut self.seen))
    }

    fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Waits for the process to end by itself; its exit status.
    fn wait_exit(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                self.drain();
                return s;
            }
            if Instant::now() > end {
                let _ = self.child.kill();
                panic!("{} still running after {timeout:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// zenohd with `config`, listening on `listen` (replacing the config's
/// endpoints), in `cwd`; up once its port accepts a TCP connection, or for
/// QUIC once its UDP socket is bound.
fn router(config: &Path, listen: &str, port: u16, cwd: &Path) -> Proc {
    let mut cmd = Command::new(common::zenohd());
    cmd.current_dir(cwd)
        .arg("-c")
        .arg(config)
        .args(["-l", listen]);
    cmd.arg("--no-multicast-scouting").env("RUST_LOG", "warn");
    let p = Proc::spawn("zenohd", cmd);
    let quic = listen.starts_with("quic/");
    let end = Instant::now() + Duration::from_secs(20);
    while !(if quic {
        udp_bound(port)
    } else {
        TcpStream::connect(("127.0.0.1", port)).is_ok()
    }) {
        assert!(Instant::now() < end, "zenohd did not listen on {listen}");
        std::thread::sleep(Duration::from_millis(20));
    }
    p
}

/// Whether a UDP socket of this namespace is bound to `port` (a QUIC
/// listener answers nothing that is not QUIC).
fn udp_bound(port: u16) -> bool {
    // The local address is the second column, `ADDR:PORT` in hex.
    let port = format!(":{port:04X}");
    ["/proc/net/udp", "/proc/net/udp6"].iter().any(|f| {
        std::fs::read_to_string(f).is_ok_and(|t| {
            t.lines().skip(1).any(|l| {
                l.split_whitespace()
                    .nth(1)
                    .is_some_and(|a| a.ends_with(&port))
            })
        })
    })
}

/// A plain router (no security): the sharding and standby tests.
fn plain_router(dir: &Path) -> (Proc, String) {
    let port = free_port();
    let config = dir.join("router.json5");
    std::fs::write(
        &config,
        r#"{ mode: "router", listen: { endpoints: [] },
             scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }"#,
    )
    .unwrap();
    let ep = format!("tcp/127.0.0.1:{port}");
    (router(&config, &ep, port, dir), ep)
}

fn tlroa() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tlroa"))
}

/// `tlroa monitor` as a client of the router at `ep`, Zenoh only.
fn monitor(id: &str, ep: &str, converters: &str, cache: &Path, extra: &[&str]) -> Proc {
    let mut cmd = tlroa();
    cmd.current_dir(repo())
        .args(["monitor", "--preset", "paper-table1", "--no-dds"])
        .args(["--zenoh-mode", "client", "--zenoh-connect", ep])
        .args(["--node-id", id, "--converters", converters, "--json"])
        .args(extra)
        .env("XDG_CACHE_HOME", cache);
    Proc::spawn(id, cmd)
}

/// The paper-table1 fault scenario for converter `id`, `duration_s` long.
fn scenario(dir: &Path, id: &str, duration_s: f64) -> PathBuf {
    let text =
        std::fs::read_to_string(repo().join("launch-scripts/scenarios/paper-fault-rom.toml"))
            .expect("scenario");
    let text = text
        .replace(
            "converter_id = \"wt-01\"",
            &format!("converter_id = \"{id}\""),
        )
        .replace("duration_s = 3.5", &format!("duration_s = {duration_s}"));
    assert!(
        text.contains(&format!("\"{id}\"")),
        "scenario template changed"
    );
    let p = dir.join(format!("{id}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// `tlroa bench` at 1 kHz, Zenoh only, with the given connection flags.
fn bench(name: &str, scenario: &Path, zenoh: &[&str], cwd: &Path) -> Proc {
    let mut cmd = tlroa();
    cmd.current_dir(cwd)
        .arg("bench")
        .arg("--scenario")
        .arg(scenario)
        .args([
            "--rate-hz",
            "1000",
            "--no-dds",
            "--wait-subscribers-s",
            "20",
        ])
        .args(zenoh);
    Proc::spawn(name, cmd)
}

/// One output seen by the operator's tap.
#[derive(Clone, Debug)]
struct Seen {
    at: Instant,
    key: String,
    /// The attachment: which monitor produced it.
    from: String,
    margin: StabilityMargin,
}

/// An operator: subscribes to every converter's margins.
struct Tap {
    session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    got: Arc<Mutex<Vec<Seen>>>,
}

fn attachment(a: Option<&zenoh::bytes::ZBytes>) -> String {
    a.map(|a| String::from_utf8_lossy(&a.to_bytes()).into_owned())
        .unwrap_or_default()
}

impl Tap {
    async fn open(config: zenoh::Config) -> Tap {
        let session = zenoh::open(config).await.expect("operator session");
        let got: Arc<Mutex<Vec<Seen>>> = Arc::default();
        let sink = Arc::clone(&got);
        let _sub = session
            .declare_subscriber("tlroa/*/stability_margin")
            .callback(move |s| {
                let margin =
                    wire::decode::<StabilityMargin>(&s.payload().to_bytes()).unwrap_or_default();
                sink.lock().unwrap().push(Seen {
                    at: Instant::now(),
                    key: s.key_expr().to_string(),
                    from: attachment(s.attachment()),
                    margin,
                });
            })
            .await
            .expect("subscriber");
        Tap { session, _sub, got }
    }

    fn seen(&self) -> Vec<Seen> {
        self.got.lock().unwrap().clone()
    }

    async fn wait_for(&self, timeout: Duration, pred: impl Fn(&Seen) -> bool) -> Option<Seen> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Some(s) = self.got.lock().unwrap().iter().find(|s| pred(s)) {
                return Some(s.clone());
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        None
    }

    /// Every boundary reply to `tlroa/*/boundary`: (converter, attachment).
    async fn boundaries(&self) -> Vec<(String, String)> {
        let replies = self
            .session
            .get("tlroa/*/boundary")
            .consolidation(zenoh::query::ConsolidationMode::None)
            .timeout(Duration::from_secs(5))
            .await
            .expect("get");
        let mut out = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            match r.result() {
                Ok(s) => {
                    let b =
                        wire::decode::<TlroaBoundary>(&s.payload().to_bytes()).expect("boundary");
                    out.push((b.converter_id, attachment(s.attachment())));
                }
                // Said, not dropped: an empty get is then explained.
                Err(e) => eprintln!("boundary query: an error reply: {e:?}"),
            }
        }
        out
    }

    async fn close(self) {
        drop(self._sub);
        let _ = self.session.close().await;
    }
}

/// A client session of the plain router.
fn client_config(ep: &str) -> zenoh::Config {
    let cfg = tlroa::transport::Config {
        zenoh_mode: Some("client".into()),
        zenoh_connect: vec![ep.into()],
        ..tlroa::transport::Config::zenoh_only(vec![], vec![])
    };
    tlroa::transport::zenoh::session_config(&cfg).expect("client config")
}

fn converter(s: &Seen) -> &str {
    s.key.split('/').nth(1).unwrap_or("")
}

/// Two monitors split a farm by converter pattern through a real router:
/// each converter's margins and boundary replies come from its own shard's
/// monitor only (the attachment says which), and a bench SIGKILLed
/// mid-fault is stale at once through its liveliness token — well before
/// the 5 s silence timeout the monitors are given here.
#[test]
fn router_shards_a_farm_and_a_vanished_feed_is_stale_at_once() {
    let _one = serial();
    if !isolated("router_shards_a_farm_and_a_vanished_feed_is_stale_at_once") {
        return;
    }
    let dir = scratch("shards");
    let (_router, ep) = plain_router(&dir);
    let slow_timeout = ["--stale-min-s", "5", "--evict-after-s", "60"];
    let mut mon_a = monitor("mon-a", &ep, "wt-a*", &dir, &slow_timeout);
    mon_a.wait_ready();
    let mut mon_b = monitor("mon-b", &ep, "wt-b*", &dir, &slow_timeout);
    mon_b.wait_ready();
    let client = ["--zenoh-mode", "client", "--zenoh-connect", ep.as_str()];
    let (seen, boundaries, killed) = common::runtime().block_on(async {
        let tap = Tap::open(client_config(&ep)).await;
        let mut bench_a = bench("bench-a", &scenario(&dir, "wt-a1", 3.5), &client, &dir);
        let mut bench_b = bench("bench-b", &scenario(&dir, "wt-b1", 3.5), &client, &dir);
        let fault = tap
            .wait_for(Duration::from_secs(60), |s| {
                converter(s) == "wt-a1" && s.margin.phase() == Some(Phase::Fault)
            })
            .await
            .expect("a FAULT margin of wt-a1");
        tokio::time::sleep_until((fault.at + Duration::from_millis(50)).into()).await;
        // The clock starts at the signal: reaping the child can take longer
        // than the other side's reaction on a busy machine.
        let killed = Instant::now();
        bench_a.kill9();
        tokio::task::block_in_place(|| {
            assert!(bench_b.wait_exit(Duration::from_secs(60)).success());
        });
        tokio::time::sleep(Duration::from_millis(300)).await;
        let boundaries = tap.boundaries().await;
        let seen = tap.seen();
        tap.close().await;
        (seen, boundaries, killed)
    });
    let (report_a, _) = mon_a.stop_monitor();
    let (report_b, _) = mon_b.stop_monitor();

    let by: BTreeMap<&str, BTreeSet<&str>> = seen.iter().fold(BTreeMap::new(), |mut m, s| {
        m.entry(converter(s)).or_default().insert(s.from.as_str());
        m
    });
    assert_eq!(by.get("wt-a1"), Some(&BTreeSet::from(["mon-a"])), "{by:?}");
    assert_eq!(by.get("wt-b1"), Some(&BTreeSet::from(["mon-b"])), "{by:?}");
    assert_eq!(by.len(), 2, "{by:?}");
    let mut replies: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (c, from) in &boundaries {
        replies.entry(c.clone()).or_default().insert(from.clone());
    }
    assert_eq!(
        replies["wt-a1"],
        BTreeSet::from(["mon-a".to_string()]),
        "{replies:?}"
    );
    assert_eq!(
        replies["wt-b1"],
        BTreeSet::from(["mon-b".to_string()]),
        "{replies:?}"
    );
    // Each bench's stream reached its own shard's monitor only: bench B
    // sent its 3,501 samples (3.5 s at 1 kHz), bench A a few hundred before
    // it was killed; a monitor that got both would count more than 3,501.
    for r in [&report_a, &report_b] {
        let received = r["sources"]["zenoh"]["received"]
            .as_u64()
            .expect("received");
        assert!((100..=3501).contains(&received), "{r}");
        assert_eq!(r["transport"]["takeovers"], 0, "{r}");
        assert_eq!(r["transport"]["outbound_standby"], 0, "{r}");
    }
    assert!(
        report_b["sources"]["zenoh"]["received"].as_u64() >= Some(3400),
        "{report_b}"
    );

    let stale = seen
        .iter()
        .find(|s| {
            converter(s) == "wt-a1"
                && s.at >= killed
                && s.margin.data_status() == Some(DataStatus::Stale)
        })
        .expect("a stale margin of wt-a1 after its bench died");
    let after = stale.at.duration_since(killed);
    eprintln!(
        "feed SIGKILLed → stale margin through the router: {:.1} ms (silence timeout 5 s)",
        after.as_secs_f64() * 1e3
    );
    assert!(after < Duration::from_secs(2), "{after:?}");
    assert_eq!(
        stale.margin.phase(),
        Some(Phase::Fault),
        "the phase as last known"
    );
    assert!(stale.margin.ramps.iter().all(|r| !r.stable_if_cleared_now));
}

/// Two monitors of the same shard: the first publishes, the second
/// follows the same stream with its table ready and publishes nothing (no
/// stamp twice); SIGKILL of the first mid-fault, and the second takes over
/// with margins that are live (FAULT, data OK: it followed the stream).
/// Measured: SIGKILL → first margin of the standby.
#[test]
fn a_hot_standby_takes_over_when_the_active_monitor_is_killed() {
    let _one = serial();
    if !isolated("a_hot_standby_takes_over_when_the_active_monitor_is_killed") {
        return;
    }
    let dir = scratch("standby");
    let (_router, ep) = plain_router(&dir);
    let mut active = monitor("mon-p", &ep, "*", &dir, &[]);
    active.wait_ready();
    let mut standby = monitor("mon-s", &ep, "*", &dir, &[]);
    standby.wait_ready();
    standby.wait_for("standby for converters", Duration::from_secs(10));
    let client = ["--zenoh-mode", "client", "--zenoh-connect", ep.as_str()];
    let (seen, killed) = common::runtime().block_on(async {
        let tap = Tap::open(client_config(&ep)).await;
        let mut feed = bench("bench", &scenario(&dir, "wt-01", 3.5), &client, &dir);
        let fault = tap
            .wait_for(Duration::from_secs(60), |s| {
                s.margin.phase() == Some(Phase::Fault)
            })
            .await
            .expect("a FAULT margin");
        tokio::time::sleep_until((fault.at + Duration::from_millis(60)).into()).await;
        // Taken before the signal: the standby may take over while the
        // killed process is still being reaped.
        let killed = Instant::now();
        active.kill9();
        tokio::task::block_in_place(|| {
            assert!(feed.wait_exit(Duration::from_secs(60)).success());
        });
        tokio::time::sleep(Duration::from_millis(300)).await;
        let seen = tap.seen();
        tap.close().await;
        (seen, killed)
    });
    let (report, lines) = standby.stop_monitor();
    assert!(lines.iter().any(|l| l.contains("takes over")), "{lines:#?}");
    assert_eq!(report["transport"]["takeovers"], 1, "{report}");
    assert!(
        report["transport"]["outbound_standby"].as_u64() > Some(0),
        "{report}"
    );

    let before: Vec<&Seen> = seen.iter().filter(|s| s.at < killed).collect();
    assert!(
        before.len() > 50,
        "{} margins before the kill",
        before.len()
    );
    assert!(
        before.iter().all(|s| s.from == "mon-p"),
        "the standby published"
    );
    let stamps: BTreeSet<_> = before
        .iter()
        .map(|s| (s.margin.stamp.sec, s.margin.stamp.nanosec))
        .collect();
    assert_eq!(stamps.len(), before.len(), "a margin published twice");
    let first = seen
        .iter()
        .find(|s| s.from == "mon-s")
        .expect("the standby took over");
    assert!(seen
        .iter()
        .filter(|s| s.at > first.at)
        .all(|s| s.from == "mon-s"));
    let takeover = first.at.saturating_duration_since(killed);
    let gap = seen
        .iter()
        .rfind(|s| s.from == "mon-p")
        .map(|last| first.at.duration_since(last.at));
    eprintln!(
        "takeover: SIGKILL → first margin of the standby {:.1} ms (last margin of the active → first of the standby {:.1} ms)",
        takeover.as_secs_f64() * 1e3,
        gap.unwrap_or_default().as_secs_f64() * 1e3
    );
    assert!(takeover < Duration::from_secs(1), "{takeover:?}");
    assert_eq!(
        first.margin.phase(),
        Some(Phase::Fault),
        "{:?}",
        first.margin
    );
    assert_eq!(
        first.margin.data_status(),
        Some(DataStatus::Ok),
        "{:?}",
        first.margin
    );
}

/// The secure router of `launch-scripts/deploy/` with certificates made
/// here (a CA; router, monitor, bench and operator certificates; a rogue CA).
struct Farm {
    dir: PathBuf,
    /// The router's endpoint (QUIC).
    ep: String,
    _router: Proc,
}

fn secure_farm(dir: &Path) -> Farm {
    let gen = repo().join("launch-scripts/deploy/gen-certs.sh");
    let run = |out: &Path, hosts: &[&str]| {
        let status = Command::new("bash")
            .arg(&gen)
            .arg(out)
            .arg("DNS:localhost,IP:127.0.0.1")
            .args(hosts)
            .stdout(Stdio::null())
            .status()
            .expect("gen-certs.sh");
        assert!(status.success());
    };
    run(
        dir,
        &["monitor-1=monitor", "bench=bench", "operator=operator"],
    );
    run(&dir.join("rogue"), &["operator=operator"]);
    // The router's password dictionary (the clients' files hold the same).
    std::fs::write(
        dir.join("router/certs/users.txt"),
        "bench:bench-password-change-me\nmonitor:monitor-password-change-me\noperator:operator-password-change-me\n",
    )
    .unwrap();
    let port = free_port();
    let ep = format!("quic/127.0.0.1:{port}");
    let router = router(
        &repo().join("launch-scripts/deploy/router.json5"),
        &ep,
        port,
        &dir.join("router"),
    );
    Farm {
        dir: dir.to_path_buf(),
        ep,
        _router: router,
    }
}

impl Farm {
    /// `launch-scripts/deploy/<role>.json5` for host `host`, its cert paths
    /// made absolute (this process cannot change directory), connecting to
    /// the router.
    fn client(&self, role: &str, host: &str) -> zenoh::Config {
        let mut c =
            zenoh::Config::from_file(repo().join(format!("launch-scripts/deploy/{role}.json5")))
                .expect("role config");
        let certs = self.dir.join(host).join("certs");
        let q = |p: PathBuf| format!("{:?}", p.display().to_string());
        for (key, file) in [
            ("root_ca_certificate", "ca.pem".to_string()),
            ("connect_certificate", format!("{role}.pem")),
            ("connect_private_key", format!("{role}.key")),
        ] {
            c.insert_json5(&format!("transport/link/tls/{key}"), &q(certs.join(file)))
                .unwrap();
        }
        c.insert_json5("connect/endpoints", &format!("[{:?}]", self.ep))
            .unwrap();
        c
    }

    /// An operator's client that offers no certificate of its own.
    fn without_certificate(&self) -> zenoh::Config {
        let mut c = self.client("operator", "operator");
        c.insert_json5("transport/link/tls/enable_mtls", "false")
            .unwrap();
        for key in ["connect_certificate", "connect_private_key"] {
            c.insert_json5(&format!("transport/link/tls/{key}"), "null")
                .unwrap();
        }
        c
    }

    /// `monitor-1` (`paper-table1`, Zenoh only) with the reference monitor
    /// config and its certificates, a client of the router.
    fn monitor(&self) -> Proc {
        let mut cmd = tlroa();
        cmd.current_dir(self.dir.join("monitor-1"))
            .args(["monitor", "--preset", "paper-table1", "--no-dds"])
            .args(["--node-id", "monitor-1", "--json"])
            .arg("--zenoh-config")
            .arg(repo().join("launch-scripts/deploy/monitor.json5"))
            .args(["--zenoh-connect", &self.ep])
            .env("XDG_CACHE_HOME", &self.dir);
        Proc::spawn("monitor-1", cmd)
    }
}

/// QUIC (TLS 1.3 over UDP) with mutual authentication, user/password and
/// the router's access-control list, all from `launch-scripts/deploy/`,
/// every link QUIC (each process is given the QUIC endpoint only):
/// - refused: no client certificate; a certificate of another CA; a valid
///   certificate with a wrong password;
/// - an authenticated operator cannot inject a measurement (the monitor
///   never sees it: no margin of that converter) nor a fake margin (other
///   operators never see it), and a bench cannot put a margin either;
/// - the legitimate path works: bench → router → monitor → router →
///   operator, margins attributed to the monitor, boundary queries answered.
#[test]
fn the_secure_router_refuses_what_the_access_list_forbids() {
    let _one = serial();
    if !isolated("the_secure_router_refuses_what_the_access_list_forbids") {
        return;
    }
    let dir = scratch("secure");
    let farm = secure_farm(&dir);
    let cfg = |role: &str| repo().join(format!("launch-scripts/deploy/{role}.json5"));
    let mut mon = farm.monitor();
    mon.wait_ready();

    let no_boundary = common::runtime().block_on(async {
        // Refused at the door.
        let no_cert = farm.without_certificate();
        let mut rogue = farm.client("operator", "operator");
        let rogue_certs = dir.join("rogue/operator/certs");
        for (key, file) in [
            ("connect_certificate", "operator.pem"),
            ("connect_private_key", "operator.key"),
        ] {
            rogue
                .insert_json5(
                    &format!("transport/link/tls/{key}"),
                    &format!("{:?}", rogue_certs.join(file).display().to_string()),
                )
                .unwrap();
        }
        let mut wrong_password = farm.client("operator", "operator");
        wrong_password
            .insert_json5("transport/auth/usrpwd/password", r#""guessed""#)
            .unwrap();
        for (what, c) in [
            ("no client certificate", no_cert),
            ("a certificate of another CA", rogue),
            ("a wrong password", wrong_password),
        ] {
            let r = zenoh::open(c).await;
            assert!(r.is_err(), "a client with {what} was let in");
            eprintln!(
                "refused: {what}: {}",
                r.err().map(|e| e.to_string()).unwrap_or_default()
            );
        }

        // Let in, with the rights of their identity.
        // Two operator screens of the same identity: one watches, the other
        // tries what operators may not.
        let tap = Tap::open(farm.client("operator", "operator")).await;
        let intruder = zenoh::open(farm.client("operator", "operator"))
            .await
            .expect("an authenticated operator");
        let bench_identity = zenoh::open(farm.client("bench", "bench"))
            .await
            .expect("an authenticated bench");
        let mut feed = bench(
            "bench",
            &scenario(&dir, "wt-01", 3.5),
            &[
                "--zenoh-config",
                cfg("bench").to_str().unwrap(),
                "--zenoh-connect",
                &farm.ep,
            ],
            &dir.join("bench"),
        );
        let first = tap
            .wait_for(Duration::from_secs(60), |s| converter(s) == "wt-01")
            .await
            .expect("the legitimate path: a margin of wt-01");
        assert_eq!(first.from, "monitor-1");
        let fake_margin = wire::encode(&StabilityMargin {
            converter_id: "wt-01".into(),
            ..StabilityMargin::default()
        })
        .unwrap();
        for k in 0..50u32 {
            let mut m = tlroa::wire::ConverterMeasurement {
                converter_id: "wt-evil".into(),
                v_d: 563.4,
                ..Default::default()
            };
            m.stamp.sec = 1000 + k as i32;
            let m = wire::encode(&m).unwrap();
            intruder.put("tlroa/wt-evil/measurement", m).await.unwrap();
            intruder
                .put("tlroa/wt-01/stability_margin", fake_margin.clone())
                .attachment("intruder")
                .await
                .unwrap();
            bench_identity
                .put("tlroa/wt-01/stability_margin", fake_margin.clone())
                .attachment("bench-intruder")
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::task::block_in_place(|| {
            assert!(feed.wait_exit(Duration::from_secs(60)).success());
        });
        // Over `tls/` this get came back empty in 3 CI and test-all runs
        // under load: the monitor had died of SIGSEGV in a `tx-0` thread (the
        // kernel log: a write into read-only memory in rustls) — zenoh
        // 1.10.2's TLS link races its reader and writer on one rustls
        // stream (eclipse-zenoh/zenoh#2557). Hence QUIC, and `tls/` refused.
        let boundaries = tap.boundaries().await;
        let seen = tap.seen();
        assert!(
            seen.iter().any(|s| s.margin.phase() == Some(Phase::Fault)),
            "the fault seen over QUIC"
        );
        assert!(
            seen.iter().all(|s| s.from == "monitor-1"),
            "an output not from the monitor reached an operator: {:?}",
            seen.iter().map(|s| &s.from).collect::<BTreeSet<_>>()
        );
        assert!(
            seen.iter().all(|s| converter(s) == "wt-01"),
            "an injected measurement reached the monitor"
        );
        assert!(seen.len() > 100, "{} margins", seen.len());
        assert!(boundaries
            .iter()
            .all(|(c, from)| c == "wt-01" && from == "monitor-1"));
        let _ = intruder.close().await;
        let _ = bench_identity.close().await;
        tap.close().await;
        boundaries.is_empty()
    });
    let (report, _) = mon.stop_monitor();
    // After the monitor's report (its takeovers, lost and failed outputs):
    // what it says is the evidence should the get come back empty again.
    assert!(
        !no_boundary,
        "no boundary reply; the monitor's report: {report}"
    );
    // The bench's 3,501 samples and nothing else (50 injected would show).
    let received = report["sources"]["zenoh"]["received"].as_u64();
    assert!(received <= Some(3501), "{report}");
    assert!(report["accepted"].as_u64() > Some(3000), "{report}");
    assert_eq!(report["missing"], 0, "{report}");
}

/// Hosts of the multi-host test: network namespaces made here (inside the
/// test's own private one), each joined to a bridge by a veth pair, with
/// addresses that exist only inside them (10.77.0.0/24).
struct Hosts {
    /// (name, the process holding its namespace)
    hosts: Vec<(String, Child)>,
}

const SUBNET: &str = "10.77.0";

fn ip(args: &[&str]) {
    let status = Command::new("ip").args(args).status().expect("ip");
    assert!(status.success(), "ip {args:?}");
}

impl Hosts {
    /// Host i gets `10.77.0.(i+1)` on its `eth0`; this namespace (the
    /// operator's screen: the test's own subscriber) `10.77.0.100` on the
    /// bridge.
    fn new(names: &[&str]) -> Hosts {
        ip(&["link", "add", "tlroa-br", "type", "bridge"]);
        ip(&[
            "addr",
            "add",
            &format!("{SUBNET}.100/24"),
            "dev",
            "tlroa-br",
        ]);
        ip(&["link", "set", "tlroa-br", "up"]);
        let own = std::fs::read_link("/proc/self/ns/net").expect("own netns");
        let mut hosts = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let holder = Command::new("unshare")
                .args(["--net", "--", "sleep", "3600"])
                .spawn()
                .expect("unshare");
            let ns = format!("/proc/{}/ns/net", holder.id());
            let end = Instant::now() + Duration::from_secs(10);
            while std::fs::read_link(&ns).ok().is_none_or(|l| l == own) {
                assert!(Instant::now() < end, "namespace of {name}");
                std::thread::sleep(Duration::from_millis(5));
            }
            let veth = format!("tlroa-v{i}");
            let pid = holder.id().to_string();
            ip(&[
                "link", "add", &veth, "type", "veth", "peer", "name", "eth0", "netns", &pid,
            ]);
            ip(&["link", "set", &veth, "master", "tlroa-br"]);
            ip(&["link", "set", &veth, "up"]);
            hosts.push((name.to_string(), holder));
            let h = Hosts::run_in(&hosts, name);
            for args in [
                vec!["link", "set", "lo", "up"],
                vec![
                    "addr",
                    "add",
                    &format!("{SUBNET}.{}/24", i + 1),
                    "dev",
                    "eth0",
                ],
                vec!["link", "set", "eth0", "up"],
            ] {
                let mut c = h("ip");
                assert!(
                    c.args(&args).status().expect("ip").success(),
                    "{name}: ip {args:?}"
                );
            }
        }
        Hosts { hosts }
    }

    fn run_in<'a>(hosts: &'a [(String, Child)], name: &str) -> impl Fn(&str) -> Command + 'a {
        let pid = hosts
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c.id())
            .unwrap_or_else(|| panic!("no host {name}"));
        move |program: &str| {
            let mut c = Command::new("nsenter");
            c.arg(format!("--net=/proc/{pid}/ns/net"))
                .arg("--")
                .arg(program);
            c
        }
    }

    /// `program` run on host `name`.
    fn cmd(&self, name: &str, program: &str) -> Command {
        Hosts::run_in(&self.hosts, name)(program)
    }

    fn addr(&self, name: &str) -> String {
        let i = self
            .hosts
            .iter()
            .position(|(n, _)| n == name)
            .expect("host");
        format!("{SUBNET}.{}", i + 1)
    }

    /// Cuts (or restores) host `name`'s link at the bridge: no FIN, no
    /// RST, the packets just stop.
    fn link(&self, name: &str, up: bool) {
        let i = self
            .hosts
            .iter()
            .position(|(n, _)| n == name)
            .expect("host");
        ip(&[
            "link",
            "set",
            &format!("tlroa-v{i}"),
            if up { "up" } else { "down" },
        ]);
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for (_, h) in &mut self.hosts {
            let _ = h.kill();
            let _ = h.wait();
        }
        let _ = Command::new("ip")
            .args(["link", "del", "tlroa-br"])
            .status();
    }
}

/// The farm path across hosts (bench, router, two monitors of one shard,
/// the operator), every hop over the bridge: the first monitor's link is
/// cut 50 ms into the fault and restored 4 s later. While it is cut the
/// router drops it after its 2 s lease, its token with it, and the standby
/// takes over; the cut monitor, which lost the router and the feed's token
/// with it, marks the converter stale; once restored, margins go on.
#[test]
fn across_hosts_a_cut_monitor_is_replaced_by_its_standby() {
    let _one = serial();
    if !isolated("across_hosts_a_cut_monitor_is_replaced_by_its_standby") {
        return;
    }
    let dir = scratch("hosts");
    let hosts = Hosts::new(&["router", "bench", "monitor-1", "monitor-2"]);
    let port = 7447;
    let router_ep = format!("tcp/{}:{port}", hosts.addr("router"));
    let lease = r#"transport: { link: { tx: { lease: 2000, keep_alive: 4 } } }"#;
    let router_cfg = dir.join("router.json5");
    std::fs::write(
        &router_cfg,
        format!(
            r#"{{ mode: "router", listen: {{ endpoints: [] }},
                 scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }}, {lease} }}"#
        ),
    )
    .unwrap();
    let client_cfg = dir.join("client.json5");
    std::fs::write(
        &client_cfg,
        format!(
            r#"{{ mode: "client", scouting: {{ multicast: {{ enabled: false }} }}, {lease} }}"#
        ),
    )
    .unwrap();
    let _router = {
        let mut cmd = hosts.cmd("router", common::zenohd().to_str().unwrap());
        cmd.arg("-c")
            .arg(&router_cfg)
            .args(["-l", &router_ep, "--no-multicast-scouting"]);
        let p = Proc::spawn("zenohd", cmd);
        let end = Instant::now() + Duration::from_secs(20);
        while TcpStream::connect((hosts.addr("router").as_str(), port)).is_err() {
            assert!(Instant::now() < end, "zenohd on the router host");
            std::thread::sleep(Duration::from_millis(20));
        }
        p
    };
    let zenoh_flags = |cmd: &mut Command| {
        cmd.arg("--zenoh-config")
            .arg(&client_cfg)
            .args(["--zenoh-connect", &router_ep]);
    };
    let spawn_monitor = |host: &str| {
        let mut cmd = hosts.cmd(host, env!("CARGO_BIN_EXE_tlroa"));
        cmd.current_dir(repo()).args([
            "monitor",
            "--preset",
            "paper-table1",
            "--no-dds",
            "--node-id",
            host,
            "--json",
        ]);
        zenoh_flags(&mut cmd);
        cmd.env("XDG_CACHE_HOME", &dir);
        let mut p = Proc::spawn(host, cmd);
        p.wait_ready();
        p
    };
    let mon_1 = spawn_monitor("monitor-1");
    let mut mon_2 = spawn_monitor("monitor-2");
    mon_2.wait_for("standby for converters", Duration::from_secs(10));
    let op_cfg = {
        let mut c = zenoh::Config::from_file(&client_cfg).expect("client config");
        c.insert_json5("connect/endpoints", &format!("[{router_ep:?}]"))
            .unwrap();
        c
    };
    let (seen, cut, restored) = common::runtime().block_on(async {
        let tap = Tap::open(op_cfg).await;
        let mut feed = {
            let mut cmd = hosts.cmd("bench", env!("CARGO_BIN_EXE_tlroa"));
            cmd.current_dir(repo())
                .arg("bench")
                .arg("--scenario")
                .arg(scenario(&dir, "wt-01", 9.0))
                .args([
                    "--rate-hz",
                    "1000",
                    "--no-dds",
                    "--wait-subscribers-s",
                    "20",
                ]);
            zenoh_flags(&mut cmd);
            Proc::spawn("bench", cmd)
        };
        let fault = tap
            .wait_for(Duration::from_secs(60), |s| {
                s.margin.phase() == Some(Phase::Fault)
            })
            .await
            .expect("a FAULT margin");
        tokio::time::sleep_until((fault.at + Duration::from_millis(50)).into()).await;
        hosts.link("monitor-1", false);
        let cut = Instant::now();
        tokio::time::sleep(Duration::from_secs(4)).await;
        hosts.link("monitor-1", true);
        let restored = Instant::now();
        tokio::task::block_in_place(|| {
            assert!(feed.wait_exit(Duration::from_secs(60)).success());
        });
        tokio::time::sleep(Duration::from_millis(300)).await;
        let seen = tap.seen();
        tap.close().await;
        (seen, cut, restored)
    });
    let (_, lines_1) = mon_1.stop_monitor();
    let (report_2, lines_2) = mon_2.stop_monitor();

    let before: Vec<&Seen> = seen.iter().filter(|s| s.at < cut).collect();
    assert!(!before.is_empty() && before.iter().all(|s| s.from == "monitor-1"));
    let cut_window: Vec<&Seen> = seen
        .iter()
        .filter(|s| s.at > cut && s.at < restored)
        .collect();
    let first_2 = cut_window
        .iter()
        .find(|s| s.from == "monitor-2")
        .expect("the standby took over while monitor-1 was cut");
    let takeover = first_2.at.duration_since(cut);
    eprintln!(
        "link cut → first margin of the standby across hosts: {:.0} ms (lease 2 s)",
        takeover.as_secs_f64() * 1e3
    );
    assert!(takeover < Duration::from_secs(4), "{takeover:?}");
    assert!(
        lines_2.iter().any(|l| l.contains("takes over")),
        "{lines_2:#?}"
    );
    assert!(
        report_2["transport"]["takeovers"].as_u64() >= Some(1),
        "{report_2}"
    );
    assert!(
        lines_1.iter().any(|l| l.contains("STALE")),
        "monitor-1 never marked the converter stale while cut: {lines_1:#?}"
    );
    let after: Vec<&Seen> = seen.iter().filter(|s| s.at > restored).collect();
    assert!(
        after.len() >= 10,
        "{} margins after the link came back",
        after.len()
    );
}

/// CPU time [s] a process has used so far (utime + stime, /proc).
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime, stime are fields 14 and 15 of stat: 12 and 13 after ")".
    (ticks(11) + ticks(12)) / 100.0
}

/// What one load run measured.
#[derive(Debug)]
struct Load {
    sent: u64,
    accepted: u64,
    margins_published: u64,
    margins_seen: u64,
    latency_p50_ms: f64,
    latency_p99_ms: f64,
    /// CPU seconds per 1,000 measurements: router (0 peer-to-peer), the two
    /// monitors together, this process (the feed and the operator).
    cpu_router: f64,
    cpu_monitors: f64,
    cpu_feed_operator: f64,
}

/// 100 converters at 1 kHz for `seconds` from one feed session, to two
/// monitors splitting them (`wt-0*`, `wt-1*`… by the first digit of the
/// number: 50 each), and an operator subscriber of every margin; through
/// the router (`via_router`) or peer to peer (the feed and the operator
/// connected to both monitors). Latency: the measurement's stamp (wall
/// clock when it was sent) to the margin's arrival at the operator.
fn load_run(dir: &Path, via_router: bool, converters: usize, seconds: f64) -> Load {
    const RATE_HZ: f64 = 1000.0;
    let ids: Vec<String> = (0..converters)
        .map(|i| format!("wt-{}{i:02}", i % 2))
        .collect();
    // Steady operation: the paper-table1 plant with its fault after the run.
    // (only the first `seconds` of it are simulated: the samples are lazy)
    let sc_path = scenario(dir, "wt-load", 1001.0);
    let text = std::fs::read_to_string(&sc_path)
        .unwrap()
        .replace("inception_s = 0.2 ", "inception_s = 1000.0 ")
        .replace("clearing_s = 0.45 ", "clearing_s = 1000.25 ");
    std::fs::write(&sc_path, text).unwrap();
    let mut sc = tlroa::bench::Scenario::from_toml_file(&sc_path).expect("scenario");
    sc.output_rate_hz = RATE_HZ;
    let rows: Vec<tlroa::wire::ConverterMeasurement> = tlroa::bench::Simulation::new(&sc)
        .expect("simulation")
        .map(|r| r.expect("sample").sample.to_measurement())
        .take((seconds * RATE_HZ) as usize)
        .collect();

    let (router, monitor_ep, feed_connect): (Option<Proc>, [String; 2], Vec<String>) = if via_router
    {
        let (r, ep) = plain_router(dir);
        (Some(r), [ep.clone(), ep.clone()], vec![ep])
    } else {
        let eps = [free_port(), free_port()].map(|p| format!("tcp/127.0.0.1:{p}"));
        (None, eps.clone(), eps.to_vec())
    };
    let mut monitors = Vec::new();
    for (i, pattern) in ["wt-0*", "wt-1*"].iter().enumerate() {
        let id = format!("load-{i}");
        let mut cmd = tlroa();
        cmd.current_dir(repo())
            .args([
                "monitor",
                "--preset",
                "paper-table1",
                "--no-dds",
                "--node-id",
                &id,
            ])
            .args(["--converters", pattern, "--json"])
            .env("XDG_CACHE_HOME", dir);
        if via_router {
            cmd.args(["--zenoh-mode", "client", "--zenoh-connect", &monitor_ep[i]]);
        } else {
            cmd.args(["--zenoh-listen", &monitor_ep[i]]);
        }
        let mut p = Proc::spawn(&id, cmd);
        p.wait_ready();
        monitors.push(p);
    }
    let session_cfg = |connect: Vec<String>| tlroa::transport::Config {
        zenoh_mode: Some(if via_router { "client" } else { "peer" }.into()),
        zenoh_connect: connect,
        ..tlroa::transport::Config::zenoh_only(vec![], vec![])
    };
    let cpu0 = |monitors: &[Proc], router: &Option<Proc>| {
        (
            router.as_ref().map_or(0.0, |r| cpu_s(r.child.id())),
            monitors.iter().map(|m| cpu_s(m.child.id())).sum::<f64>(),
            cpu_s(std::process::id()),
        )
    };
    let (sent, margins_seen, latencies, cpu) = common::runtime().block_on(async {
        let tap = Tap::open(
            tlroa::transport::zenoh::session_config(&session_cfg(feed_connect.clone())).unwrap(),
        )
        .await;
        let mut feed = tlroa::transport::feed::Feed::open(&session_cfg(feed_connect.clone()))
            .await
            .expect("feed");
        for id in &ids {
            let missing = feed
                .wait_for_subscribers(id, Duration::from_secs(20))
                .await
                .expect("wait");
            assert!(missing.is_empty(), "no monitor for {id}");
        }
        let start_cpu = cpu0(&monitors, &router);
        let epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap();
        let t0 = tokio::time::Instant::now();
        let mut sent = 0u64;
        for row in &rows {
            let at = Duration::from_secs_f64(row.stamp.as_secs_f64());
            tokio::time::sleep_until(t0 + at).await;
            let stamp = epoch + at;
            for id in &ids {
                let m = tlroa::wire::ConverterMeasurement {
                    converter_id: id.clone(),
                    stamp: tlroa::wire::Time {
                        sec: stamp.as_secs() as i32,
                        nanosec: stamp.subsec_nanos(),
                    },
                    ..row.clone()
                };
                feed.send(&m).await.expect("send");
                sent += 1;
            }
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        let end_cpu = cpu0(&monitors, &router);
        // Before the feed closes (its tokens' end makes stale margins).
        let seen = tap.seen();
        tap.close().await;
        feed.close().await;
        let now_wall = std::time::SystemTime::now();
        let now_mono = Instant::now();
        // Arrival wall time of each margin, from its monotonic instant.
        let latencies: Vec<f64> = seen
            .iter()
            .filter(|s| s.margin.data_status() != Some(DataStatus::Stale))
            .map(|s| {
                let arrived = now_wall - now_mono.duration_since(s.at);
                let arrived_s = arrived
                    .duration_since(std::time::UNIX_EPOCH)
                    .unwrap()
                    .as_secs_f64();
                (arrived_s - s.margin.stamp.as_secs_f64()) * 1e3
            })
            .collect();
        let cpu = (
            end_cpu.0 - start_cpu.0,
            end_cpu.1 - start_cpu.1,
            end_cpu.2 - start_cpu.2,
        );
        (sent, latencies.len() as u64, latencies, cpu)
    });
    let mut accepted = 0;
    let mut margins_published = 0;
    for m in monitors {
        let (r, _) = m.stop_monitor();
        accepted += r["accepted"].as_u64().unwrap_or(0);
        margins_published += r["margins_published"].as_u64().unwrap_or(0);
    }
    drop(router);
    let mut l = latencies;
    l.sort_by(f64::total_cmp);
    let q = |p: f64| {
        l.get(((l.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let per_k = 1000.0 / sent.max(1) as f64;
    Load {
        sent,
        accepted,
        margins_published,
        margins_seen,
        latency_p50_ms: q(0.5),
        latency_p99_ms: q(0.99),
        cpu_router: cpu.0 * per_k,
        cpu_monitors: cpu.1 * per_k,
        cpu_feed_operator: cpu.2 * per_k,
    }
}

/// `converters` at 1 kHz through the router to two sharded monitors and
/// an operator, then the same peer to peer; latency and CPU reported
/// (README); none lost: every measurement accepted by the monitor of its
/// shard, every margin published reaches the operator.
fn load(name: &str, converters: usize) {
    let _one = serial();
    if !isolated(name) {
        return;
    }
    let seconds: f64 = std::env::var("TLROA_LOAD_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|s: &f64| (0.5..=60.0).contains(s))
        .unwrap_or(2.0);
    let dir = scratch("load");
    for via_router in [true, false] {
        let l = load_run(&dir, via_router, converters, seconds);
        eprintln!(
            "load {}: {} measurements, {} accepted, {}/{} margins at the operator, latency p50 {:.2} ms p99 {:.2} ms, CPU s per 1000 measurements: router {:.4}, monitors {:.4}, feed+operator {:.4}",
            if via_router { "through the router" } else { "peer to peer" },
            l.sent,
            l.accepted,
            l.margins_seen,
            l.margins_published,
            l.latency_p50_ms,
            l.latency_p99_ms,
            l.cpu_router,
            l.cpu_monitors,
            l.cpu_feed_operator
        );
        assert_eq!(l.sent, (seconds * 1000.0) as u64 * converters as u64);
        assert_eq!(l.accepted, l.sent, "{l:?}");
        assert_eq!(l.margins_seen, l.margins_published, "{l:?}");
        assert!(l.latency_p50_ms.is_finite() && l.latency_p99_ms >= l.latency_p50_ms);
    }
}

/// The CI size: 20 converters at 1 kHz for 2 s, none lost.
#[test]
fn load_of_20_converters_through_the_router_and_peer_to_peer() {
    load(
        "load_of_20_converters_through_the_router_and_peer_to_peer",
        20,
    );
}

/// The issue's size, 100 converters at 1 kHz, none lost: five processes
/// (bench, router, two monitors, operator) on one machine, so a release
/// build (README: `cargo test --release --test deploy -- --ignored
/// load_of_100`).
#[test]
#[ignore = "the full-size load: a release build's figures, run by hand"]
fn load_of_100_converters_through_the_router_and_peer_to_peer() {
    load(
        "load_of_100_converters_through_the_router_and_peer_to_peer",
        100,
    );
}
