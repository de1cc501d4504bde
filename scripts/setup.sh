#!/usr/bin/env bash
# Sets up somv2v in ./.venv from a bare machine.
#   scripts/setup.sh            runtime only (live pipeline: no torch, no Sionna)
#   scripts/setup.sh all        runtime + training (torch CPU) + ray tracing (Sionna RT) + the TR 38.901
#                               baseline (Sionna) + Ray (dataset scale-out) + log import (io) + Foxglove view
#                               (view) + test tools
#   scripts/setup.sh train,dev  any comma-separated list of extras
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
# A bare machine may be running apt itself (unattended upgrades at boot, another set-up): wait for its lock
# rather than fail on it.
APT="apt-get -o DPkg::Lock::Timeout=600"
[ "$extras" = "all" ] && extras="train,rt,baselines,ray,io,view,dev"
if [[ ",$extras," == *",rt,"* ]]; then
    # Dr.Jit's LLVM backend (Sionna RT on CPU) crashes with Debian's libLLVM 15; libLLVM 19 works.
    if [ ! -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so ] && [ ! -e /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 ]; then
        if command -v apt-get >/dev/null; then
            SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
            $SUDO $APT update -qq && $SUDO $APT install -y -qq libllvm19
        else
            echo "setup: Sionna RT on CPU needs libLLVM 19; install it with your package manager" >&2
        fi
    fi
fi
if [[ ",$extras," == *",dev,"* ]] && ! command -v ip >/dev/null && command -v apt-get >/dev/null; then
    # `ip` (iproute2) for the two-host test in network namespaces (tests/test_two_hosts.py; skipped without it)
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO $APT update -qq && $SUDO $APT install -y -qq iproute2 || echo "setup: no iproute2; the two-host test will be skipped" >&2
fi
if [ ! -x .venv/bin/python ]; then
    if ! python3 -m venv .venv 2>/dev/null; then  # Debian's python3 ships venv separately
        rm -rf .venv
        SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        $SUDO $APT update -qq && $SUDO $APT install -y -qq python3-venv
        python3 -m venv .venv
    fi
fi
.venv/bin/python -m pip install -q --upgrade pip
if [ -n "$extras" ]; then spec=".[${extras}]"; else spec="."; fi
.venv/bin/python -m pip install -q -e "$spec"
echo "setup: installed somv2v${extras:+ with extras [$extras]} into .venv (activate: source .venv/bin/activate)"
