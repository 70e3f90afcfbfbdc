"""docker-compose.yml validated offline against the Compose specification (no engine here)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from ruamel.yaml import YAML

ROOT = Path(__file__).resolve().parents[1]


def test_compose_file_matches_the_compose_spec() -> None:
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "check-jsonschema"), "--builtin-schema",
         "vendor.compose-spec", str(ROOT / "docker-compose.yml")],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_compose_api_uses_the_data_volume_and_health_endpoint() -> None:
    compose = YAML(typ="safe").load((ROOT / "docker-compose.yml").read_text())
    api = compose["services"]["api"]
    assert "flatcell-data:/data" in api["volumes"]
    assert api["environment"]["FLATCELL_DATA_DIR"] == "/data"
    assert "/api/health" in " ".join(api["healthcheck"]["test"])
    assert (ROOT / "Dockerfile").exists()
    worker = compose["services"]["worker"]
    assert worker["command"] == ["flatcell", "worker"]
    assert "flatcell-data:/data" in worker["volumes"]  # the same volume as the API
    assert worker["depends_on"]["api"]["condition"] == "service_healthy"


def test_compose_keeps_the_unauthenticated_viewer_off_the_host() -> None:
    compose = YAML(typ="safe").load((ROOT / "docker-compose.yml").read_text())
    worker = compose["services"]["worker"]
    # viser has no authentication: reachable on the compose network (for the API's proxy),
    # never published on the host.
    assert worker["environment"]["FLATCELL_VISER_HOST"] == "0.0.0.0"
    assert "ports" not in worker
    assert compose["services"]["api"]["ports"] == ["8000:8000"]
