"""The dataset build on Ray: one task per shard, on a local Ray or a cluster (the `ray` extra).

Each task builds one shard with the same ``SnapshotBuilder`` code as the local process pool,
and returns its arrays; the driver writes them atomically into the dataset. Shards are
therefore identical to the pool's for the same settings (the LiDAR noise is seeded per
vehicle and snapshot, and the ray tracer is deterministic), and a cluster needs no shared
file system. Ray reuses its worker processes, so each keeps a small cache of builders
(one per scenario and VTD); tasks are submitted scene by scene, with a bounded number in
flight, so that a worker mostly meets the scene it already has.

GPUs: with ``gpus_per_task > 0`` each task claims that share of a GPU; Sionna RT then runs on
Dr.Jit's CUDA backend in that worker (its results may differ from the CPU backend's in the
last bits, so keep one backend per dataset).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from somv2v.errors import SomError

_CACHE = None  # per Ray worker process: BuilderCache


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast on a cluster address nobody answers: ``ray.init`` would retry for minutes."""
    import socket

    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise SomError(f"--ray {address}: expected HOST:PORT (or ray://HOST:PORT, or auto)")
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout_s)
    except OSError as e:
        raise SomError(f"--ray {address}: no Ray cluster answers there ({e.strerror or e})") from None
    # Ray's GCS (and its client server) speaks gRPC: an HTTP/2 server answers the client preface with a SETTINGS
    # frame. Anything else (the dashboard's 8265 given for the GCS's 6379, another service) made ray.init retry
    # for ever (a scale-out review: killed after 533 s)
    try:
        with sock:
            sock.sendall(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00")
            head = b""
            while len(head) < 9:
                got = sock.recv(9 - len(head))
                if not got:
                    break
                head += got
    except OSError:
        head = b""
    if len(head) < 9 or head[3] != 0x04:
        raise SomError(f"--ray {address}: something answers there, but not Ray's GCS (a gRPC server): give the "
                       f"cluster's GCS address (port 6379 by default; 8265 is its dashboard)")


def _build_remote(cfg, task):
    global _CACHE
    from somv2v.world.dataset import BuilderCache, build_task

    if _CACHE is None or _CACHE.cfg != cfg:
        _CACHE = BuilderCache(cfg)
    return build_task(_CACHE, task)


def run_tasks_on_ray(tasks, cfg, address: str = "local", on_done=None, gpus_per_task: float | None = None,
                     max_in_flight: int | None = None, local_cpus: int | None = None) -> None:
    """``local_cpus``: the CPUs a local Ray gets (--workers): it ran one Sionna builder (~0.75 GB) per CPU of the
    machine whatever --workers said (a scale-out review)."""
    try:
        import ray
    except ImportError:
        raise SomError("--ray needs Ray: install the `ray` extra (scripts/setup.sh ray, or pip install -e '.[ray]')") from None
    from somv2v.world.dataset import shard_name, write_shard

    gpus = float(os.environ.get("SOMV2V_RAY_GPUS_PER_TASK", "0")) if gpus_per_task is None else gpus_per_task
    started = False
    if not ray.is_initialized():
        # The package must be importable on the workers: ship this checkout's code with the job.
        root = str(Path(__file__).resolve().parents[2])
        env = {"working_dir": root, "excludes": [".git", ".venv", "data*", "runs", "bags", "*.onnx.tmp"]}
        try:
            if address == "local":
                # address="local" starts one here: ray.init() alone joined whatever RAY_ADDRESS or the last `ray
                # start` named (a scale-out review: hung on a stale RAY_ADDRESS)
                ray.init(address="local", num_cpus=local_cpus, include_dashboard=False, log_to_driver=False,
                         runtime_env={"env_vars": {"PYTHONPATH": root}})
            else:
                check_reachable(address)
                ray.init(address=address, log_to_driver=False, runtime_env=env)
        except SomError:
            raise
        except Exception as e:  # a wrong address or an unreachable cluster: one line
            raise SomError(f"--ray {address}: could not start or join Ray ({type(e).__name__}: {e})") from None
        started = True
    try:
        remote = ray.remote(num_cpus=1, num_gpus=gpus, max_retries=2)(_build_remote)
        cfg_ref = ray.put(cfg)
        limit = max_in_flight or max(2, int(2 * ray.cluster_resources().get("CPU", 2)))
        pending, it = {}, iter(tasks)  # tasks arrive ordered by scene and VTD
        while True:
            while len(pending) < limit:
                t = next(it, None)
                if t is None:
                    break
                pending[remote.remote(cfg_ref, t)] = t
            if not pending:
                break
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                t = pending.pop(ref)
                try:
                    arrays = ray.get(ref)
                except Exception as e:
                    # the task's own exception (RayTaskError.cause), not Ray's coloured task header
                    cause = getattr(e, "cause", None) or e
                    text = re.sub(r"\x1b\[[0-9;]*m", "", str(cause)).strip().splitlines() or [""]
                    raise SomError(f"a Ray build task failed on {Path(t.scenario).name} {t.vtd} snapshot "
                                   f"{t.snapshot}: {type(cause).__name__}: {text[0][:300]}") from None
                write_shard(Path(t.out_dir) / shard_name(t.snapshot), arrays)
                if on_done:
                    on_done()
    finally:
        if started:
            ray.shutdown()
