"""Run a LaunchSpec: one process per node, prefixed logs, respawn, clean shutdown.

Shutdown (Ctrl-C, SIGTERM, or a required node ending): SIGTERM to every child's process
group, SIGKILL to a child still there after its node's stop_timeout (1.2 s; a recorder 10 s),
or at once on a second Ctrl-C / SIGTERM; with the default timeouts every node but a recorder
is gone within 2 s.
Children run in their own sessions (a terminal's Ctrl-C reaches only the launcher, which
then stops them in order) and get PR_SET_PDEATHSIG, so a SIGKILLed launcher leaves no
orphans either. A node that exits with code 2 reported a configuration error (bad
parameter, missing model): respawning cannot fix that, so the launch stops with code 2.

Respawn backs off: the n-th crash in a row waits respawn_delay * 2**(n-1) (at most
respawn_max_delay); after respawn_max crashes in a row the node is given up; a run of at
least respawn_reset_s counts as stable and starts the series over. The launch ends when
every node has finished, the master it started itself not counted. That master is respawned
like a node (0.2 s, backing off to 2 s, without limit): the nodes' data does not go through it,
and they register again with the new one.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

from . import config, master
from .launch_file import LaunchError, LaunchSpec, NodeSpec
from .params import CHECK_ENV, to_assignments

MASTER_HUNG_S = 6.0    # a master the launcher started that answers no ping this long, while its process lives, is killed
_print_lock = threading.Lock()


def _say(prefix: str, line: str) -> None:
    with _print_lock:
        sys.stdout.write(f"[{prefix}] {line}\n")
        sys.stdout.flush()


class RespawnPolicy:
    """When (and whether) to restart a node that crashed: exponential backoff, a limit, a reset when stable."""

    def __init__(self, delay: float, max_count: int, max_delay: float, reset_s: float):
        self.delay, self.max_count, self.max_delay, self.reset_s = delay, max_count, max_delay, reset_s
        self.crashes = 0  # in a row

    def on_crash(self, uptime_s: float) -> float | None:
        """Seconds to wait before the restart, or None: give up."""
        if uptime_s >= self.reset_s:
            self.crashes = 0
        self.crashes += 1
        if self.max_count and self.crashes > self.max_count:
            return None
        return min(self.delay * 2 ** (self.crashes - 1), max(self.max_delay, self.delay))


class Child:
    def __init__(self, spec: NodeSpec, env: dict):
        self.spec, self.env = spec, env
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.respawn_at: float | None = None
        self.started_at = 0.0
        self.policy = RespawnPolicy(spec.respawn_delay, spec.respawn_max, spec.respawn_max_delay, spec.respawn_reset_s)

    def command(self) -> list[str]:
        return [sys.executable, "-u", "-m", "runtime.runner", self.spec.node,
                *to_assignments(self.spec.params, self.spec.remap, self.spec.name)]

    def start(self) -> None:
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen(self.command(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env, start_new_session=True, text=True, bufsize=1, errors="replace")
        self.pump = threading.Thread(target=self._pump, args=(self.proc,), daemon=True)
        self.pump.start()

    def drain(self) -> None:
        """Wait for the last lines of an exited child (its error message comes before our report)."""
        if getattr(self, "pump", None) is not None:
            self.pump.join(0.5)

    def _pump(self, proc) -> None:
        for line in proc.stdout:
            _say(self.spec.name, line.rstrip("\n"))

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig) -> None:
        if self.alive():
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass


class Launcher:
    def __init__(self, spec: LaunchSpec):
        self.spec = spec
        self.children: list[Child] = []
        self.stop_requested = False
        self.exit_code = 0
        self.signals = 0             # SIGINT/SIGTERM received: a second one during shutdown kills at once
        self._need_master = False    # set by the foreign-master watcher; the supervisor starts one
        self._claim_id = None        # this launch's reservation of its node names on the master

    def _env(self) -> dict:
        env = dict(os.environ)
        env.update(self.spec.env)
        env["SOMV2V_LAUNCHED"] = "1"
        env["PYTHONUNBUFFERED"] = "1"
        env.setdefault("SOMV2V_MASTER_URI", config.master_uri())
        # one BLAS/OpenMP thread per node: several nodes share few cores, and idle BLAS threads spin
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        return env

    def _on_signal(self, signum, _frame) -> None:
        self.stop_requested = True
        self.signals += 1

    def run(self) -> int:
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        self.master_child = None
        try:
            env = self._env()
            uri = env["SOMV2V_MASTER_URI"]
            self.uri, self.env = uri, env
            if self.spec.master == "auto" and not master.is_running(uri):
                self._start_master()
                # the master that answers may be another launch's, started at the same instant (ours then fails to
                # bind, and the supervisor says so): the reservation settles which graph runs
                self._refuse_a_second_graph(uri)
            elif self.spec.master == "false" and not master.is_running(uri):
                raise LaunchError(f"{self.spec.path} says master: false, but no master answers at {uri}")
            else:
                self._refuse_a_second_graph(uri)
                if self.spec.master == "auto" and _local(uri):   # another launch's master here: take over if it goes
                    threading.Thread(target=self._watch_foreign_master, args=(uri,), daemon=True).start()
            _say("launch", f"master {uri}; starting {', '.join(n.name for n in self.spec.nodes)}")
            for ns in self.spec.nodes:
                c = Child(ns, env)
                c.start()
                self.children.append(c)
            self._supervise()
        finally:
            if self._claim_id:     # names its nodes never registered are free again at once
                master.request({"op": "unclaim", "id": self._claim_id}, self.uri, 200)
            self.shutdown()
            for s, h in old.items():
                signal.signal(s, h)
        return self.exit_code

    def _spawn_master(self) -> "Child":
        # respawned like a node, without limit: the nodes keep their data flowing without it and
        # re-register with a fresh one (review, nineteenth session: a SIGKILLed master stopped the launch)
        # the master holds this launch's claim from its first answer (master._starter_claim): claimed after the
        # ping, another launch that found the master up in between took the names (CI, 24th session)
        m = Child(NodeSpec("master", "master", respawn=True, respawn_delay=0.2, respawn_max=0,
                           respawn_max_delay=2.0), dict(self.env, **{master.STARTER_CLAIM_ENV: json.dumps(
                               self._claim_request())}))
        m.start()
        self.children.append(m)
        self.master_child = m
        threading.Thread(target=self._watch_master, args=(m, self.uri), daemon=True).start()
        return m

    def _start_master(self) -> None:
        m = self._spawn_master()
        end = time.monotonic() + 15   # it answers in 0.2 s on an idle host; a loaded CI host is far slower
        while True:
            rep = master.request({"op": "ping"}, self.uri, 200) or {}
            if rep.get("ok") and rep.get("pid") == m.proc.pid:
                return
            if not m.alive() and not rep.get("ok"):   # it may have died of another's bind; that one may be slow
                rep = master.request({"op": "ping"}, self.uri, 1000) or {}
            if rep.get("ok") and not m.alive():
                # ours could not bind: another launch, started at the same instant, has the port; its master
                # holds that launch's names from its start, so this one's claim is refused (Registry.claim)
                return
            if not m.alive() or time.monotonic() > end or self.stop_requested:
                raise LaunchError(f"the master did not start at {self.uri} (see [master] lines above)")
            time.sleep(0.02)     # another's master answering while ours still starts: do not spin on pings

    def _claim_request(self) -> dict:
        """The reservation of this launch's node names (Registry.claim); one id for the launch's life."""
        if self._claim_id is None:
            self._claim_id = f"launch-{socket.gethostname()}-{os.getpid()}-{time.monotonic_ns()}"
        return {"op": "claim", "id": self._claim_id, "names": [ns.name for ns in self.spec.nodes],
                "pid": os.getpid(), "host": socket.gethostname()}

    def _refuse_a_second_graph(self, uri: str) -> None:
        """A second `somv2v launch crossroad` on a running graph's master started a duplicate of every node
        under the same names, and the two graphs fed each other stale scans (hundreds of rejections, p50 384 ms)
        until one stopped (a README probe and a fault probe, 22nd session). ROS 2 warns of duplicate names;
        here the launch stops, with one line, before it starts anything. The names are reserved on the master
        in one request (Registry.claim), so two launches started at the same instant cannot both pass: reading
        the node list first let both through, neither having registered a node yet."""
        here = socket.gethostname()
        rep = master.request(self._claim_request(), uri, 1000) or {}
        if rep.get("ok"):
            return
        clash = rep.get("clash")
        if not isinstance(clash, list):      # a master of an older somv2v (no claims): read its node list
            self._claim_id = None
            rep = master.request({"op": "list"}, uri, 1000) or {}
            # a node of this host whose process is gone (a killed launch: no bye) is listed until it expires
            # (3 s): it must not refuse a relaunch right after
            live = {n.get("node") for n in rep.get("nodes") or [] if isinstance(n, dict)
                    and not master.gone_here(n, here)}
            clash = [ns.name for ns in self.spec.nodes if ns.name in live]
        if clash:
            self._claim_id = None
            # the master's own words say whether a launch still starting holds them (a review, 23rd session)
            why = rep.get("error") if isinstance(rep.get("error"), str) and "being started" in rep.get("error") else ""
            raise LaunchError(f"{', '.join(map(str, clash))} already run on the master at {uri} (another launch of "
                              f"this graph?): stop it first, rename these nodes, or give this launch its own master "
                              f"(SOMV2V_MASTER_URI=tcp://127.0.0.1:PORT)" + (f"; the master says: {why[:300]}" if why
                                                                             else ""))

    def _watch_foreign_master(self, uri: str) -> None:
        """A `master: auto` launch that found another's master starts its own when that one stops answering for
        MASTER_HUNG_S (the launch that had started it ended): its nodes then find each other again. Before, they
        went on unregistered, and a respawned node stayed cut off (a fault probe, 22nd session)."""
        last_ok = time.monotonic()
        while not self.stop_requested and self.master_child is None:
            time.sleep(1.0)
            if master.is_running(uri, 500):
                last_ok = time.monotonic()
            elif time.monotonic() - last_ok > MASTER_HUNG_S:
                _say("launch", f"the master at {uri} has answered nothing for {MASTER_HUNG_S:g} s; starting one")
                # started by the supervisor's (main) thread: PR_SET_PDEATHSIG fires when the creating *thread*
                # ends, so a master started here died with this thread
                self._need_master = True
                return

    def _watch_master(self, m: "Child", uri: str) -> None:
        """Kill the master this launch started when its process lives but has answered no ping for MASTER_HUNG_S
        (then it is respawned as if it had crashed). A hung master (a fault probe, 21st session: SIGSTOP) was not
        noticed, and a node respawned meanwhile found no publishers until it thawed."""
        last_ok = time.monotonic()
        while not self.stop_requested:
            time.sleep(1.0)
            if not m.alive():
                last_ok = time.monotonic()   # dead or being respawned: the supervisor's business
                continue
            if master.is_running(uri, 500):
                last_ok = time.monotonic()
            elif time.monotonic() - last_ok > MASTER_HUNG_S and time.monotonic() - m.started_at > MASTER_HUNG_S:
                _say("launch", f"the master at {uri} has answered nothing for {MASTER_HUNG_S:g} s; restarting it")
                m.signal(signal.SIGKILL)
                last_ok = time.monotonic()

    def _supervise(self) -> None:
        while not self.stop_requested:
            time.sleep(0.05)
            if self._need_master:
                self._need_master = False
                if not master.is_running(self.uri, 500):   # another launch may have been quicker
                    self._spawn_master()
            now = time.monotonic()
            running = 0
            for c in list(self.children):
                # the master serves the nodes; it is not a node that keeps the launch going
                is_master = c is self.master_child or c.spec.node == "master"
                if c.alive():
                    running += 0 if is_master else 1
                    continue
                if c.respawn_at is not None:
                    if now >= c.respawn_at:
                        c.respawn_at = None
                        c.restarts += 1
                        _say("launch", f"respawning {c.spec.name} (restart {c.restarts})")
                        c.start()
                    running += 0 if is_master else 1
                    continue
                if c.proc is None or getattr(c, "reported", False):
                    continue
                c.reported = True
                c.drain()
                rc = c.proc.returncode
                _say("launch", f"{c.spec.name} exited with code {rc}")
                if is_master and rc != 0 and master.is_running(self.uri, 500):
                    # it could not bind: another launch's master took the port first; that one serves us
                    _say("launch", f"another master answers at {self.uri}; using it")
                    self.children.remove(c)
                    self.master_child = None
                    threading.Thread(target=self._watch_foreign_master, args=(self.uri,), daemon=True).start()
                    continue
                if is_master and rc == 2:
                    # the master is respawned whatever it said (a port held by a stopped master, say): the nodes'
                    # data flows without it, and stopping every node for it would be worse (review, 22nd session)
                    rc = 1
                if rc == 2 and not (c.restarts and c.spec.respawn):
                    _say("launch", f"{c.spec.name} reported a configuration error; stopping")
                    self.exit_code = 2
                    return
                if rc == 2:
                    # on a respawn the node ran before: a model or parameter file being rewritten, say; a crash of
                    # this node (backed off, then given up), not the end of every other (a fault probe, 22nd session)
                    _say("launch", f"{c.spec.name} reported a configuration error on restart {c.restarts}; "
                                   f"treating it as a crash")
                if c.spec.respawn and rc != 0:
                    wait = c.policy.on_crash(now - c.started_at)
                    if wait is not None:
                        c.reported = False
                        c.respawn_at = now + wait
                        _say("launch", f"{c.spec.name}: restart in {wait:.2f} s (crash {c.policy.crashes} in a row)")
                        running += 0 if is_master else 1
                        continue
                    _say("launch", f"{c.spec.name} crashed {c.policy.crashes} times in a row; giving up "
                                   f"(respawn_max {c.spec.respawn_max})")
                    self.exit_code = self.exit_code or 1
                if c.spec.required or is_master:
                    _say("launch", f"{c.spec.name} is required; stopping")
                    self.exit_code = rc if rc else 0
                    return
            if running == 0:
                _say("launch", "all nodes have exited")
                return

    def shutdown(self) -> None:
        live = [c for c in self.children if c.alive()]
        if not live:
            return
        _say("launch", f"stopping {len(live)} process(es)")
        for c in live:
            c.signal(signal.SIGTERM)
        # each its own grace (the node's stop_timeout: a recorder 10 s to finish its bag, which a loaded machine
        # could take past the others' 1.2 s; a fault probe, 22nd session); the others are not held up by it
        t0 = time.monotonic()
        waiting = list(live)
        signals0 = self.signals
        while waiting:
            now = time.monotonic()
            hurry = self.signals > signals0   # a second Ctrl-C: no more waiting, as ROS 2 launch
            for c in list(waiting):
                if not c.alive():
                    waiting.remove(c)
                elif hurry or now - t0 >= c.spec.stop_timeout:
                    _say("launch", f"{c.spec.name}: killing it (a second signal)" if hurry else
                         f"{c.spec.name} did not stop in {c.spec.stop_timeout:g} s; killing it")
                    c.signal(signal.SIGKILL)
                    waiting.remove(c)
            if waiting:
                time.sleep(0.02)
        for c in live:
            try:
                c.proc.wait(0.5)
            except subprocess.TimeoutExpired:
                pass
            c.drain()


def _local(uri: str) -> bool:
    """A master URI this host could bind (ipc, loopback, this host's name): only such a master is taken over when
    it goes; a remote one is waited for (a blip of the network must not make us bind another host's address)."""
    if uri.startswith("ipc://"):
        return True
    host = uri[6:].rpartition(":")[0].strip("[]")
    return host in ("127.0.0.1", "localhost", "::1", "*", "0.0.0.0", socket.gethostname()) or host.startswith("127.")


def check_nodes(spec: LaunchSpec, timeout_s: float = 120.0) -> list[tuple[str, str]]:
    """Run every node of ``spec`` in check mode (runtime.params.CHECK_ENV), all at once: each reads and checks
    its parameters and the files they name, then exits without touching the bus. -> [(node name, its error
    line)] for the nodes that refused theirs (empty: every node would start)."""
    env = Launcher(spec)._env()
    env[CHECK_ENV] = "1"
    env["SOMV2V_LOG_LEVEL"] = "WARNING"
    env.pop("SOMV2V_PROFILE", None)   # a check's profile would replace a real run's (review)
    procs = [(c.spec.name, subprocess.Popen(c.command(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                            stdin=subprocess.DEVNULL, env=env, text=True, errors="replace"))
             for c in (Child(ns, env) for ns in spec.nodes)]
    failed, end = [], time.monotonic() + timeout_s
    for name, proc in procs:
        try:
            _, err = proc.communicate(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            failed.append((name, f"its check did not finish in {timeout_s:g} s"))
            continue
        if proc.returncode != 0:
            lines = [ln for ln in err.splitlines() if ln.strip()]
            failed.append((name, lines[-1] if lines else f"its check exited with {proc.returncode}"))
    return failed
