"""Launch files and the launcher: validation, overrides, respawn, shutdown within 2 s, nothing left behind."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runtime import launcher, master
from runtime.graph import free_port
from runtime.launch_file import LaunchError, apply_overrides, load_launch, parse_launch
from tests.master_wait import wait_for_master

pytestmark = pytest.mark.timeout(120)  # every test here is bounded, even if a process hangs

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("text, match", [
    ("nodes: [", "not valid YAML at line"),
    ("- a\n- b", "mapping"),
    ("foo: 1\nnodes: [{node: scar}]", "unknown top-level key"),
    ("nodes: []", "non-empty list"),
    ("nodes: [{node: nosuch}]", "'nosuch' is not a node type"),
    ("nodes: [{node: scar}, {node: scar}]", "used twice"),
    ("nodes: [{node: scar, colour: red}]", "unknown key"),
    ("nodes: [{node: scar, remap: {a: b}}]", "remap"),
    ("nodes: [{node: scar, respawn: maybe}]", "respawn"),
    ("nodes: [{node: scar, params: [1]}]", "params"),
    ("master: sometimes\nnodes: [{node: scar}]", "master"),
])
def test_bad_launch_files_name_the_problem(text, match):
    with pytest.raises(LaunchError, match=match) as exc:
        parse_launch(text, "x.yaml")
    assert "x.yaml" in str(exc.value)


def test_shipped_launch_file_is_valid_and_has_18_links():
    from runtime.launch_file import resolve
    spec = resolve(load_launch(ROOT / "launch" / "crossroad.yaml"), [])
    assert [n.node for n in spec.nodes][:2] == ["lidar_sim", "scar"]
    links = [l for n in spec.nodes if n.node == "channel" for l in n.params["links"]]
    assert len([n for n in spec.nodes if n.node == "channel"]) == 2   # channel workers: 2
    from somv2v.world.scenario import load_scenario
    assert sorted(links) == sorted(ln.name for ln in load_scenario().links)
    assert spec.nodes[1].params["links"] == "all"
    assert load_launch("crossroad").path == spec.path  # a bare name finds the shipped file


def test_overrides_target_one_node_or_every_node_that_has_the_key():
    spec = parse_launch("nodes: [{node: scar, params: {model: a}}, {node: channel, params: {vtd: high}}]")
    apply_overrides(spec, ["scar.model:=b.onnx", "vtd:=low", "/x:=/y", "channel./p:=/q"])
    assert spec.nodes[0].params == {"model": "b.onnx"} and spec.nodes[1].params == {"vtd": "low"}
    assert spec.nodes[0].remap == {"/x": "/y"} and spec.nodes[1].remap == {"/x": "/y", "/p": "/q"}
    with pytest.raises(LaunchError, match="no node named"):
        apply_overrides(spec, ["nobody.x:=1"])
    with pytest.raises(LaunchError, match="no node in"):
        apply_overrides(spec, ["colour:=red"])
    with pytest.raises(LaunchError, match="key:=value"):
        apply_overrides(spec, ["scar.model"])


def _cli(*args, env=None, timeout=60):
    return subprocess.run([sys.executable, "-m", "runtime.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def test_cli_bad_launch_file_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes: [{node: nosuch}]")
    r = _cli("launch", str(bad))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "nosuch" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _cli("launch", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "no such file" in r.stderr


def _state(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return None


def _alive(pid):
    return _state(pid) not in (None, "Z")


def _graph_pids(uri, names, timeout=30):
    """pids of the master and of the named nodes, once all have registered."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rep = master.request({"op": "list"}, uri, 300)
        ping = master.request({"op": "ping"}, uri, 300)
        if rep and ping:
            pids = {n["node"]: n["pid"] for n in rep["nodes"]}
            if set(names) <= set(pids):
                return [ping["pid"]] + [pids[n] for n in names]
        time.sleep(0.1)
    raise AssertionError(f"nodes {names} did not register")


LAUNCH = """
nodes:
  - node: synthetic_lidar
    name: steady
    params: {vehicles: [Car1], rate_hz: 10, n_points: 100}
  - node: synthetic_lidar
    name: crashy
    params: {vehicles: [Car2], rate_hz: 20, n_points: 100, crash_after: 4}
    respawn: true
    respawn_delay: 0.1
"""


@pytest.fixture
def launched(tmp_path):
    f = tmp_path / "two.yaml"
    f.write_text(LAUNCH)
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri)
    log = open(tmp_path / "log.txt", "w+")
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", str(f)], env=env, stdout=log,
                         stderr=subprocess.STDOUT, cwd=ROOT)
    yield p, uri, tmp_path / "log.txt"
    if p.poll() is None:
        p.kill()
    log.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_shutdown_within_2s_leaves_no_process(launched, sig):
    p, uri, log = launched
    pids = _graph_pids(uri, ["steady", "crashy"])
    # the crashing node is respawned (a new pid registers under the same name)
    end = time.monotonic() + 20
    while "respawning crashy" not in log.read_text():
        assert time.monotonic() < end, log.read_text()
        time.sleep(0.1)
    pids += _graph_pids(uri, ["crashy"])[1:]
    t0 = time.monotonic()
    p.send_signal(sig)
    p.wait(5)
    took = time.monotonic() - t0
    text = log.read_text()
    assert took < 2.0, f"shutdown took {took:.2f} s"
    assert p.returncode == 0, text
    end = time.monotonic() + 0.5
    while any(_alive(x) for x in pids) and time.monotonic() < end:
        time.sleep(0.02)
    assert not [x for x in pids if _alive(x)], "processes left behind"
    # every line of a node is prefixed with its name
    assert "[steady]" in text or "[master]" in text
    assert all(line.startswith("[") for line in text.splitlines() if line.strip())


def test_killed_launcher_takes_its_nodes_along(launched):
    p, uri, _ = launched
    pids = _graph_pids(uri, ["steady"])
    p.kill()  # SIGKILL: no chance to clean up; PR_SET_PDEATHSIG stops the children
    p.wait(5)
    end = time.monotonic() + 3
    while any(_alive(x) for x in pids) and time.monotonic() < end:
        time.sleep(0.05)
    assert not [x for x in pids if _alive(x)]


def test_configuration_error_in_a_node_stops_the_launch(tmp_path):
    f = tmp_path / "bad_model.yaml"
    f.write_text("nodes: [{node: scar, params: {model: /nonexistent/model.onnx}, respawn: true}]")
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    r = _cli("launch", str(f), env=env, timeout=90)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "/nonexistent/model.onnx" in r.stdout and "no such" in r.stdout
    assert "Traceback" not in r.stdout + r.stderr


def test_a_killed_master_is_respawned_and_the_launch_goes_on(launched):
    """Review, nineteenth session: SIGKILL of the master the launch had started stopped the whole launch
    ("master is required; stopping"), though the data never goes through the master."""
    p, uri, log = launched
    first = _graph_pids(uri, ["steady"])
    os.kill(first[0], signal.SIGKILL)
    end = time.monotonic() + 20
    while "respawning master" not in log.read_text():
        assert p.poll() is None and time.monotonic() < end, log.read_text()
        time.sleep(0.1)
    again = _graph_pids(uri, ["steady"])   # a new master, and the node registered with it again
    assert again[0] != first[0] and again[1] == first[1] and p.poll() is None, log.read_text()
    p.send_signal(signal.SIGINT)
    assert p.wait(5) == 0


def test_a_hung_master_is_restarted_and_the_nodes_register_again(launched):
    """A fault probe (21st session): a master that lives but answers nothing (SIGSTOP here) was not noticed, and a
    node respawned meanwhile found no publishers until it thawed. The launcher kills it after MASTER_HUNG_S of
    silence and respawns it."""
    p, uri, log = launched
    first = _graph_pids(uri, ["steady"])
    time.sleep(launcher.MASTER_HUNG_S)   # the master must have run that long before a silence counts
    os.kill(first[0], signal.SIGSTOP)
    end = time.monotonic() + launcher.MASTER_HUNG_S + 15
    while "has answered nothing" not in log.read_text():
        assert p.poll() is None and time.monotonic() < end, log.read_text()
        time.sleep(0.2)
    again = _graph_pids(uri, ["steady"])
    assert again[0] != first[0] and again[1] == first[1] and p.poll() is None, log.read_text()
    assert not _alive(first[0])
    p.send_signal(signal.SIGINT)
    assert p.wait(5) == 0


def test_each_node_gets_its_own_stop_timeout_and_a_recorder_a_long_one():
    """A fault probe (22nd session): Ctrl-C SIGKILLed every node still running after 1.2 s, a launched recorder
    finishing a big bag on a loaded machine too (its bag then needed `bag recover`). stop_timeout per node
    (ROS 2 launch's sigterm_timeout): 1.2 s by default, 10 s for a recorder; the others are not held up."""
    import signal
    import time

    from runtime.launch_file import parse_launch
    from runtime.launcher import Launcher
    spec = parse_launch("nodes:\n  - node: lidar_sim\n  - node: recorder\n  - node: monitor\n    stop_timeout: 0.3\n")
    assert [n.stop_timeout for n in spec.nodes] == [1.2, 10.0, 0.3]
    with pytest.raises(LaunchError, match="stop_timeout"):
        parse_launch("nodes:\n  - node: monitor\n    stop_timeout: -1\n")

    class Fake:       # a child that stops `after` s after SIGTERM, or never
        def __init__(self, name, grace, after):
            self.spec = type("S", (), {"name": name, "stop_timeout": grace})()
            self.after, self.t_term, self.killed_at = after, None, None
            self.proc = type("P", (), {"wait": lambda self, t: 0})()

        def alive(self):
            return self.killed_at is None and (self.t_term is None or time.monotonic() - self.t_term < self.after)

        def signal(self, sig):
            if sig == signal.SIGTERM:
                self.t_term = time.monotonic()
            else:
                self.killed_at = time.monotonic() - self.t_term

        def drain(self):
            pass
    stuck, slow_bag = Fake("scar", 0.3, 1e9), Fake("recorder", 10.0, 0.8)
    ln = Launcher(spec)
    ln.children = [stuck, slow_bag]
    ln.shutdown()
    assert 0.3 <= stuck.killed_at < 0.6            # killed at its own timeout
    assert slow_bag.killed_at is None               # left to finish its bag (0.8 s, past 0.3)
    # a second Ctrl-C while it waits for the recorder: everything left is killed at once
    slow_bag = Fake("recorder", 10.0, 1e9)
    ln.children = [slow_bag]
    import threading
    threading.Timer(0.3, lambda: ln._on_signal(signal.SIGINT, None)).start()
    ln.shutdown()
    assert 0.25 <= slow_bag.killed_at < 1.0


def test_a_second_launch_of_a_running_graph_on_its_master_is_refused(bus):
    """A README probe and a fault probe (22nd session): `somv2v launch crossroad` twice on one master ran two
    of every node under the same names, feeding each other stale scans, without a word."""
    from runtime import transport
    with transport.Node("monitor") as live:
        end = time.monotonic() + 5
        while not live.master_seen:
            live.spin_once(0.05)
            assert time.monotonic() < end
        ln = launcher.Launcher(parse_launch("nodes:\n  - node: monitor\n"))
        with pytest.raises(LaunchError, match="monitor already run on the master .* stop it first"):
            ln.run()
        assert ln.children == []       # nothing was started


def test_a_configuration_error_on_a_respawn_is_a_crash_of_that_node_not_the_end_of_the_launch():
    """A fault probe (22nd session): scar's model file rewritten mid-run, scar SIGKILLed, its respawn exited 2
    ("not a loadable ONNX model") and the launcher stopped every other node too."""
    ln = launcher.Launcher(parse_launch("nodes:\n  - node: monitor\n"))
    ln.uri, ln.master_child = "tcp://127.0.0.1:1", None
    c = _ExitedTwo(ln, "scar", restarts=1, respawn_max=3)
    ln.children = [c]
    ln._supervise()
    assert ln.exit_code != 2 and c.policy.crashes == 1 and ln.stop_requested   # backed off and restarted
    ln = launcher.Launcher(parse_launch("nodes:\n  - node: monitor\n"))
    first = _ExitedTwo(ln, "scar", restarts=0, respawn_max=3)                   # on the first start: stop
    ln.uri, ln.master_child, ln.children = "tcp://127.0.0.1:1", None, [first]
    ln._supervise()
    assert ln.exit_code == 2


def test_a_launch_on_another_launchs_master_starts_its_own_when_that_one_goes(tmp_path):
    """A fault probe (22nd session): the launch that had started the master ended; the second launch's nodes
    went on unregistered and a respawned node of it stayed cut off, though its file said `master: auto`."""
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri)
    procs = []
    try:
        for name, veh in (("a_src", "Car1"), ("b_src", "Car2")):
            f = tmp_path / f"{name}.yaml"
            f.write_text(f"nodes:\n  - node: synthetic_lidar\n    name: {name}\n"
                         f"    params: {{vehicles: [{veh}], rate_hz: 2, n_points: 100}}\n")
            log = open(tmp_path / f"{name}.log", "w+")
            procs.append((subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", str(f)], env=env,
                                           stdout=log, stderr=subprocess.STDOUT, cwd=ROOT), log))
            _graph_pids(uri, [name])
        procs[0][0].send_signal(signal.SIGINT)      # the launch that owns the master ends
        procs[0][0].wait(10)
        end = time.monotonic() + 20
        while True:
            rep = master.request({"op": "list"}, uri, 300)
            if rep and any(n.get("node") == "b_src" for n in rep["nodes"]):
                break
            assert time.monotonic() < end, (tmp_path / "b_src.log").read_text()
            time.sleep(0.3)
        assert "starting one" in (tmp_path / "b_src.log").read_text()
    finally:
        for p, log in procs:
            _stop_launch(p)
            log.close()


def test_a_launch_file_may_keep_shared_anchors_under_an_x_key():
    spec = parse_launch("x_defaults: &d {vehicles: [Car1], rate_hz: 2}\nnodes:\n"
                        "  - node: synthetic_lidar\n    name: a\n    params: *d\n"
                        "  - node: synthetic_lidar\n    name: b\n    params: {<<: *d, rate_hz: 5}\n")
    assert [n.params["rate_hz"] for n in spec.nodes] == [2, 5]
    with pytest.raises(LaunchError, match="unknown top-level"):
        parse_launch("defaults: {}\nnodes:\n  - node: monitor\n")


def test_a_relaunch_right_after_a_killed_graph_is_not_refused_for_its_dead_nodes(bus):
    """A node killed without its bye stays listed for 3 s: its pid is gone, so the name is free."""
    import socket
    master.request({"op": "heartbeat", "id": "dead-1", "node": "monitor", "pid": _dead_pid_here(),
                    "host": socket.gethostname(), "subs": {}, "pubs": {}}, bus)
    ln = launcher.Launcher(parse_launch("nodes:\n  - node: monitor\n"))
    ln._refuse_a_second_graph(bus)     # no LaunchError


def _stop_launch(p) -> None:
    """Ctrl-C a launch still running; kill it if it has not stopped in 5 s."""
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()


def _dead_pid_here():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_master_that_cannot_start_is_respawned_not_the_end_of_the_launch():
    """Review (22nd session): the takeover's master could not bind (a port held by a stopped master; a remote
    URI) and exited 2, and the launcher stopped every node as for a configuration error."""
    class Running:       # a node that keeps the launch going
        spec = type("S", (), {"name": "monitor", "node": "monitor"})()
        respawn_at = None

        def alive(self):
            return True
    ln = launcher.Launcher(parse_launch("nodes:\n  - node: monitor\n"))
    m = _ExitedTwo(ln, "master", restarts=0, respawn_max=0, node="master")
    ln.uri, ln.master_child, ln.children = f"tcp://127.0.0.1:{free_port()}", m, [m, Running()]
    ln._supervise()
    assert ln.exit_code != 2 and m.policy.crashes == 1 and ln.stop_requested    # respawned


def test_only_a_local_master_is_taken_over():
    from runtime.launcher import _local
    assert _local("tcp://127.0.0.1:11511") and _local("ipc:///tmp/m") and _local("tcp://localhost:5")
    assert not _local("tcp://10.1.2.3:11511") and not _local("tcp://otherhost:11511")


class _ExitedTwo:
    """A launcher child that has exited with code 2 (a configuration error); restarting it ends the supervisor's
    loop (`launcher.stop_requested`), since the restart is what the tests look for."""

    class _Proc:
        returncode = 2

    def __init__(self, ln, name, restarts, respawn_max, node="scar"):
        from runtime.launcher import RespawnPolicy
        self.ln = ln
        self.spec = type("S", (), {"name": name, "respawn": True, "required": False, "respawn_max": respawn_max,
                                   "node": node})()
        self.proc, self.restarts, self.respawn_at, self.started_at = self._Proc(), restarts, None, 0.0
        self.policy = RespawnPolicy(0.01, respawn_max, 0.01, 10.0)

    def alive(self):
        return False

    def drain(self):
        pass

    def start(self):
        self.ln.stop_requested = True


def test_a_launchs_names_are_reserved_on_the_master_until_its_nodes_register():
    """The master settles which of two launches runs a graph (Registry.claim), in one request each."""
    import socket
    reg = master.Registry(0.0, host=socket.gethostname())
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    assert reg.handle({"op": "claim", "id": "a", "names": ["src", "mon"], **me}, 0.0)["ok"]
    rep = reg.handle({"op": "claim", "id": "b", "names": ["mon", "other"], **me}, 0.1)
    assert not rep["ok"] and rep["clash"] == ["mon"]
    assert reg.handle({"op": "claim", "id": "c", "names": ["other"], **me}, 0.2)["ok"]   # no clash: allowed
    for name in ("src", "mon"):      # a's nodes register: its reservation has served, the nodes now hold the names
        reg.handle({"op": "heartbeat", "id": f"n-{name}", "node": name, "pid": os.getpid(), "host": me["host"],
                    "subs": {}, "pubs": {}}, 0.3)
    assert "a" not in reg.claims
    assert reg.handle({"op": "claim", "id": "b", "names": ["mon"], **me}, 0.4)["clash"] == ["mon"]
    # a reservation of a launcher that is gone (this host), dropped or too old no longer counts
    reg.handle({"op": "claim", "id": "dead", "names": ["x"], "pid": _dead_pid_here(), "host": me["host"]}, 0.5)
    assert reg.handle({"op": "claim", "id": "e", "names": ["x"], **me}, 0.6)["ok"]
    reg.handle({"op": "unclaim", "id": "e"}, 0.7)
    assert reg.handle({"op": "claim", "id": "f", "names": ["x"], **me}, 0.8)["ok"]
    assert reg.handle({"op": "claim", "id": "g", "names": ["x"], **me}, 0.9 + master.CLAIM_S)["ok"]
    assert not reg.handle({"op": "claim", "id": "h", "names": "x"}, 1.0)["ok"]         # malformed: refused


def test_two_launches_of_one_graph_started_at_the_same_instant_do_not_both_run(tmp_path):
    """A fault probe (22nd session), left open then: two `somv2v launch` on one free port both found no master,
    both started one (the loser's failed to bind and it used the winner's) and both graphs ran, because the
    duplicate-name check had read the node list before either had registered a node."""
    f = tmp_path / "g.yaml"
    f.write_text("nodes:\n  - node: synthetic_lidar\n    name: src\n"
                 "    params: {vehicles: [Car1], rate_hz: 2, n_points: 100}\n")
    for attempt in range(3):
        uri = f"tcp://127.0.0.1:{free_port()}"
        env = dict(os.environ, SOMV2V_MASTER_URI=uri)
        logs = [open(tmp_path / f"l{attempt}_{i}.log", "w+") for i in range(2)]
        procs = [subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", str(f)], env=env, stdout=log,
                                  stderr=subprocess.STDOUT, cwd=ROOT) for log in logs]
        try:
            try:
                _graph_pids(uri, ["src"])
            except AssertionError as exc:     # say what each launch said (CI showed only the assertion)
                raise AssertionError(f"{exc}: {[(tmp_path / f'l{attempt}_{i}.log').read_text() for i in range(2)]}")
            end = time.monotonic() + 15       # the loser stops by itself, with the one line
            while all(p.poll() is None for p in procs) and time.monotonic() < end:
                time.sleep(0.1)
            time.sleep(1.0)
            rep = master.request({"op": "list"}, uri, 500)
            srcs = [n for n in rep["nodes"] if n.get("node") == "src"]
            texts = [(tmp_path / f"l{attempt}_{i}.log").read_text() for i in range(2)]
            assert sorted(p.poll() is None for p in procs) == [False, True], texts
            assert len(srcs) == 1, texts
            loser = texts[[p.poll() is None for p in procs].index(False)]
            assert "already run on the master" in loser, loser
        finally:
            for p in procs:
                _stop_launch(p)
            for log in logs:
                log.close()


# the launcher, slowed between its master answering and its claim (a loaded host)
_SLOW_STARTER = """
import sys, time
from runtime import cli, launcher
start = launcher.Launcher._start_master
def slow(self):
    start(self)
    time.sleep(1.5)
launcher.Launcher._start_master = slow
sys.exit(cli.main(["launch", sys.argv[1]]))
"""


def test_a_launch_that_finds_a_starting_launchs_master_is_refused_and_the_master_stays_up(tmp_path):
    """CI, 24th session: the launch that started the master claimed its names only once its master answered a
    ping, so a second launch that found the master up in that gap claimed them first. The starter was then
    refused, and its shutdown took down the master the second graph was using (no master for 6 s, until the
    second launch started one). The master now holds its starter's claim before it answers anyone."""
    f = tmp_path / "g.yaml"
    f.write_text("nodes:\n  - node: synthetic_lidar\n    name: src\n"
                 "    params: {vehicles: [Car1], rate_hz: 2, n_points: 100}\n")
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri)
    logs = [open(tmp_path / f"{k}.log", "w+") for k in ("starter", "second")]
    starter = subprocess.Popen([sys.executable, "-c", _SLOW_STARTER, str(f)], env=env, stdout=logs[0],
                               stderr=subprocess.STDOUT, cwd=ROOT)
    procs = [starter]
    try:
        wait_for_master(uri, 30, proc=starter, log=lambda: (tmp_path / "starter.log").read_text())
        first_pid = master.request({"op": "ping"}, uri, 500)["pid"]
        second = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", str(f)], env=env, stdout=logs[1],
                                  stderr=subprocess.STDOUT, cwd=ROOT)
        procs.append(second)
        assert second.wait(30) == 2, (tmp_path / "second.log").read_text()
        assert "already run on the master" in (tmp_path / "second.log").read_text()
        _graph_pids(uri, ["src"])
        time.sleep(1.0)
        ping = master.request({"op": "ping"}, uri, 500)
        assert starter.poll() is None, (tmp_path / "starter.log").read_text()
        assert ping and ping["pid"] == first_pid          # the master never went down
    finally:
        for p in procs:
            _stop_launch(p)
        for log in logs:
            log.close()


def test_a_master_holds_its_starters_claim_before_it_answers(tmp_path):
    """The claim a launcher hands its master (SOMV2V_MASTER_CLAIM) is held from the master's first answer; a
    malformed one is ignored with one warning, and the master serves."""
    uri = f"tcp://127.0.0.1:{free_port()}"
    claim = {"id": "starter", "names": ["src"], "pid": os.getpid(), "host": socket.gethostname()}
    for value, held in ((json.dumps(claim), True), ("{not json", False)):
        env = dict(os.environ, SOMV2V_MASTER_URI=uri, **{master.STARTER_CLAIM_ENV: value})
        proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "master"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        try:
            wait_for_master(uri, 30, proc=proc)
            rep = master.request({"op": "claim", "id": "other", "names": ["src"], "pid": os.getpid(),
                                  "host": socket.gethostname()}, uri, 500)
            assert rep["ok"] is (not held), rep
            if held:
                assert rep["clash"] == ["src"] and "being started by another launch" in rep["error"]
                assert master.request({**claim, "op": "claim"}, uri, 500)["ok"]   # its own id: still its own
        finally:
            proc.send_signal(signal.SIGINT)
            out = proc.communicate(timeout=20)[0]
        assert ("is not a claim of node names" in out) is (not held), out
