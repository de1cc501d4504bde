"""Review (measurement commands): the bench's core count.

1. machine_peak() times the GEMM on the CPUs this process may run on (BLAS follows the affinity mask), but divides
   by os.cpu_count(), the machine's CPUs: under `taskset -c 0` on this 2-core host it reported 109 GFLOP/s with
   cores 2 (per core 54.5, really 109), so every per-core floor (scar.features, channel.model) doubled; in a
   cpuset container of 2 of 16 CPUs, 8x (runtime/bench_floor.py machine_peak).
2. The table says "(total X ms of 200 ms on 2 cores)" whatever the host has (runtime/bench.py format_table)."""
import os

import runtime.bench_floor as bench_floor
from runtime.bench import format_table, summarize


def test_machine_peak_counts_the_cores_the_gemm_ran_on(monkeypatch):
    usable = len(os.sched_getaffinity(0))
    monkeypatch.setattr(bench_floor.os, "cpu_count", lambda: 64)   # a host of 64 CPUs, this process on `usable`
    assert bench_floor.machine_peak(repeats=1)["cores"] == usable


def test_cpu_budget_line_names_this_hosts_cores(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    row = summarize([], 1, 10)
    row["cpu_ms_per_frame"] = {"scar": 150.0, "channel_0": 20.0}
    line = [l for l in format_table(row).splitlines() if "CPU per frame" in l][0]
    assert "on 2 cores" not in line and "of 200 ms" not in line, line
