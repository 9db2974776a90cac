"""Shared fixtures: ViSP's images (Debian visp-images-data, GPL-2: read here, never copied), the
vservo CLI binary the bindings are compared with, one Ray local cluster for the batch tests.
Missing data or tools fail the tests; nothing is skipped."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

VISP = Path("/usr/share/visp-images-data/ViSP-images")


@pytest.fixture(scope="session")
def visp() -> Path:
    assert (VISP / "mire-2").is_dir(), f"{VISP}: missing (Debian package visp-images-data, scripts/deps.sh installs it)"
    return VISP


@pytest.fixture(scope="session")
def vservo_bin() -> str:
    """The CLI: $VSERVO_BIN (scripts/test sets it to the binary `cargo test` built), else on PATH."""
    b = os.environ.get("VSERVO_BIN") or shutil.which("vservo")
    assert b and os.access(b, os.X_OK), "the vservo binary: set VSERVO_BIN (scripts/test does) or put it on PATH"
    return b


@pytest.fixture(scope="session")
def cli(vservo_bin):
    """Run the CLI; returns the completed process (asserts success unless ok=False)."""

    def run(*args: str, ok: bool = True) -> subprocess.CompletedProcess:
        p = subprocess.run([vservo_bin, *map(str, args)], capture_output=True, text=True)
        if ok:
            assert p.returncode == 0, f"vservo {' '.join(map(str, args))}: {p.stderr}"
        return p

    return run


@pytest.fixture(scope="session")
def ray_cluster():
    """A Ray local cluster with 2 CPUs for the whole session."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             object_store_memory=80 * 1024 * 1024)
    yield ray
    ray.shutdown()
