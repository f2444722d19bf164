"""ROS 2 launch file of the tlroa monitor (and, optionally, the simulated lab
bench and the Rerun viewer as processes of their own).

    ros2 launch launch-scripts/tlroa.launch.py preset:=paper-table1
    ros2 launch launch-scripts/tlroa.launch.py config:=my-converter.toml rerun_save:=fault.rrd
    ros2 launch launch-scripts/tlroa.launch.py bench:=true viewer:=true

Every launch argument is listed in ARGUMENTS (name, default, description);
`ros2 launch ... --show-args` prints them. The command lines are built by
plain functions (`monitor_command`, `bench_command`, `viewer_command`) that
need no ROS installation, so `tests/launch.rs` checks every argument they
pass with `tlroa --dry-run` (the real argument parser).

Defaults are loopback-only, as the binary's: Zenoh listens on
tcp/127.0.0.1:7447, DDS stays on 127.0.0.1, the viewer binds 127.0.0.1.
"""

import os
import shlex
import shutil

# (name, default, description). Booleans are "true"/"false".
ARGUMENTS = [
    ("tlroa", "", "the tlroa binary (default: tlroa on PATH, else ~/.cache/tlroa/target/debug/tlroa)"),
    ("preset", "", "built-in parameter set: paper-eq19 (tlroa's default) or paper-table1"),
    ("config", "", "TOML file of converter parameters (overrides the preset)"),
    ("farm", "", "farm file: per-converter parameters and thresholds (monitor --farm; launch-scripts/farm.example.toml)"),
    ("zenoh", "true", "run the Zenoh transport"),
    ("zenoh_listen", "tcp/127.0.0.1:7447", "Zenoh endpoints to listen on (space-separated)"),
    ("zenoh_connect", "", "Zenoh endpoints to connect to (space-separated): peers or a router"),
    ("dds", "true", "run the ROS 2 DDS transport"),
    ("ros_namespace", "/", "namespace of the node: topics are <ns>/tlroa/..."),
    ("ros_domain_id", "", "ROS 2 domain id (default: $ROS_DOMAIN_ID, else 0)"),
    ("dds_all_interfaces", "false", "let DDS use every network interface (default 127.0.0.1 only)"),
    ("rerun_save", "", "write the monitor's Rerun recording to this .rrd file"),
    ("rerun_connect", "", "stream the recording to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy"),
    ("rerun_spawn", "false", "start a Rerun viewer from the monitor and stream to it"),
    ("monitor_args", "", "more `tlroa monitor` arguments, as one shell-quoted string"),
    ("bench", "false", "also start the simulated lab bench (`tlroa bench`), streaming to the monitor"),
    ("scenario", "", "the bench's scenario (default launch-scripts/scenarios/paper-fault-averaged.toml)"),
    ("viewer", "false", "also start the Rerun viewer on 127.0.0.1 and stream the monitor to it"),
    ("viewer_port", "9876", "the viewer's port on 127.0.0.1"),
]

HERE = os.path.dirname(os.path.abspath(__file__))


def _true(values, name):
    v = values[name].strip().lower()
    if v not in ("true", "false", "1", "0", "yes", "no"):
        raise ValueError(f"launch argument {name}:={values[name]!r} is not true or false")
    return v in ("true", "1", "yes")


def _words(values, name):
    return values[name].split()


def tlroa_binary(values):
    """The tlroa executable: the `tlroa` argument, else on PATH, else the
    project's build (launch-scripts/demo.sh builds it)."""
    if values["tlroa"]:
        return values["tlroa"]
    on_path = shutil.which("tlroa")
    if on_path:
        return on_path
    target = os.environ.get("CARGO_TARGET_DIR", os.path.expanduser("~/.cache/tlroa/target"))
    return os.path.join(target, "debug", "tlroa")


def with_defaults(values):
    """The launch arguments with every default filled in."""
    out = {name: default for name, default, _ in ARGUMENTS}
    unknown = set(values) - set(out)
    if unknown:
        raise ValueError(f"unknown launch arguments: {sorted(unknown)}")
    out.update(values)
    return out


def viewer_url(values):
    return f"rerun+http://127.0.0.1:{values['viewer_port']}/proxy"


def monitor_command(values):
    """`tlroa monitor ...` for these launch-argument values."""
    v = with_defaults(values)
    cmd = [tlroa_binary(v), "monitor"]
    for flag, name in (("--preset", "preset"), ("--config", "config"), ("--farm", "farm")):
        if v[name]:
            cmd += [flag, v[name]]
    if not _true(v, "zenoh"):
        cmd.append("--no-zenoh")
    else:
        for e in _words(v, "zenoh_listen"):
            cmd += ["--zenoh-listen", e]
        for e in _words(v, "zenoh_connect"):
            cmd += ["--zenoh-connect", e]
    if not _true(v, "dds"):
        cmd.append("--no-dds")
    else:
        cmd += ["--ros-namespace", v["ros_namespace"]]
        domain = v["ros_domain_id"] or os.environ.get("ROS_DOMAIN_ID", "")
        if domain:
            cmd += ["--ros-domain-id", domain]
        if _true(v, "dds_all_interfaces"):
            cmd.append("--dds-all-interfaces")
    if v["rerun_save"]:
        cmd += ["--rerun-save", v["rerun_save"]]
    if v["rerun_connect"]:
        cmd += ["--rerun-connect", v["rerun_connect"]]
    elif _true(v, "viewer"):
        cmd += ["--rerun-connect", viewer_url(v)]
    if _true(v, "rerun_spawn"):
        cmd.append("--rerun-spawn")
    cmd += shlex.split(v["monitor_args"])
    return cmd


def bench_command(values):
    """`tlroa bench ...` streaming to the monitor, or None without bench:=true."""
    v = with_defaults(values)
    if not _true(v, "bench"):
        return None
    scenario = v["scenario"] or os.path.join(HERE, "scenarios", "paper-fault-averaged.toml")
    cmd = [tlroa_binary(v), "bench", "--scenario", scenario, "--start-delay-s", "1"]
    zenoh = _true(v, "zenoh")
    dds = _true(v, "dds")
    if not zenoh:
        cmd.append("--no-zenoh")
    else:
        # The monitor's first listener, as a peer reaches it.
        listen = _words(v, "zenoh_listen")
        if listen:
            cmd += ["--zenoh-connect", listen[0].replace("0.0.0.0", "127.0.0.1")]
    if not dds:
        cmd.append("--no-dds")
    return cmd


def viewer_command(values):
    """The Rerun viewer, listening on loopback, or None without viewer:=true."""
    v = with_defaults(values)
    if not _true(v, "viewer"):
        return None
    return [os.path.join(HERE, "viewer.sh"), "--port", v["viewer_port"]]


# What the monitor prints on stderr once it serves margins: the bench starts then.
READY_MARKERS = ("TLRoA table ready", "TLRoA table loaded")


def commands(values):
    """(name, argv) of every process this launch starts, in start order
    (the bench once the monitor is ready, see READY_MARKERS)."""
    out = []
    for name, build in (("viewer", viewer_command), ("monitor", monitor_command), ("bench", bench_command)):
        cmd = build(values)
        if cmd is not None:
            out.append((name, cmd))
    return out


def generate_launch_description():
    # Imported here so that the command builders above load without ROS 2.
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, RegisterEventHandler
    from launch.event_handlers import OnProcessIO
    from launch.substitutions import LaunchConfiguration

    def start(context):
        values = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
        procs = {
            name: ExecuteProcess(cmd=cmd, name=f"tlroa_{name}", output="screen", sigterm_timeout="10")
            for name, cmd in commands(values)
        }
        bench = procs.pop("bench", None)
        actions = list(procs.values())
        if bench is not None:
            started = []

            def when_ready(event):
                text = event.text.decode(errors="replace")
                if not started and any(m in text for m in READY_MARKERS):
                    started.append(True)
                    return [bench]
                return None

            actions.append(RegisterEventHandler(OnProcessIO(target_action=procs["monitor"], on_stderr=when_ready)))
        return actions

    declared = [DeclareLaunchArgument(name, default_value=default, description=doc) for name, default, doc in ARGUMENTS]
    return LaunchDescription(declared + [OpaqueFunction(function=start)])
