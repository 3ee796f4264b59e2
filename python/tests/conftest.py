"""Shared helpers: the repository's fixtures and the built `lafield-validate` binary."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"


def cli_binary() -> Path:
    """The release binary (LAFIELD_VALIDATE overrides); built with cargo if it is missing."""
    given = os.environ.get("LAFIELD_VALIDATE")
    if given:
        return Path(given)
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    binary = target / "release" / "lafield-validate"
    if not binary.exists():
        subprocess.run(["cargo", "build", "--release", "--bin", "lafield-validate"], cwd=ROOT, check=True)
    return binary


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(cli_binary()), *args], capture_output=True, text=True)


def cli_json(*args: str) -> dict:
    out = run_cli(*args)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope="session")
def fixtures() -> Path:
    return FIXTURES
