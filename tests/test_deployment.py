"""docker-compose.yml validated offline against the Compose specification (no engine here)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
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


PG_PROFILE_URL = "postgresql+psycopg://flatcell:flatcell@postgres/flatcell"


def _resolved(profiles: set[str]) -> dict:
    """What `docker compose --profile ... config` resolves, offline: YAML anchors merged, `$$`
    unescaped (the file uses no other interpolation), services outside the profiles dropped."""
    text = (ROOT / "docker-compose.yml").read_text()
    assert "${" not in text.replace("$${", "")  # nothing that depends on the caller's shell
    compose = YAML(typ="safe").load(text.replace("$$", "$"))
    compose["services"] = {name: svc for name, svc in compose["services"].items()
                           if not svc.get("profiles") or set(svc["profiles"]) & profiles}
    return compose


def _select_database(tmp_path: Path, postgres_resolves: bool, compose: dict) -> dict[str, str]:
    """Run the api's entrypoint as the container would (data volume in tmp_path, `getent hosts
    postgres` answering as the compose network would) on `env`; returns what `flatcell` gets."""
    entry = compose["services"]["api"]["entrypoint"]
    assert entry[:2] == ["sh", "-c"] and compose["services"]["worker"]["entrypoint"] == entry
    script = entry[2].replace("/data/", f"{tmp_path}/data/")
    (tmp_path / "data").mkdir(parents=True, exist_ok=True)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    (bin_dir / "getent").write_text(f"#!/bin/sh\nexit {0 if postgres_resolves else 2}\n")
    (bin_dir / "getent").chmod(0o755)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin",
           **compose["services"]["api"]["environment"]}
    proc = subprocess.run(["sh", "-c", script, *entry[3:], "env"], env=env,
                          capture_output=True, text=True, timeout=30, check=True)
    return dict(line.split("=", 1) for line in proc.stdout.splitlines() if "=" in line)


def test_compose_postgres_profile_runs_api_and_workers_on_postgres(tmp_path: Path) -> None:
    plain, pg = _resolved(set()), _resolved({"postgres"})
    assert set(plain["services"]) == {"api", "worker"}
    assert set(pg["services"]) == {"api", "worker", "postgres"}
    postgres = pg["services"]["postgres"]
    user, password, db = (postgres["environment"][k] for k in
                          ("POSTGRES_USER", "POSTGRES_PASSWORD", "POSTGRES_DB"))
    assert f"postgresql+psycopg://{user}:{password}@postgres/{db}" == PG_PROFILE_URL
    assert "pg_isready" in " ".join(postgres["healthcheck"]["test"])
    for name in ("api", "worker"):
        svc = pg["services"][name]
        assert svc["environment"]["FLATCELL_POSTGRES_URL"] == PG_PROFILE_URL
        assert "FLATCELL_DATABASE_URL" not in svc["environment"]  # chosen at start, below
        # Under the profile: started once PostgreSQL is healthy. Without it: no such service,
        # and a plain `docker compose up` must not fail on the dependency.
        assert svc["depends_on"]["postgres"] == {"condition": "service_healthy",
                                                 "required": False}
    # The entrypoint: PostgreSQL when the profile's service is on the network, and from then on
    # for that data volume; SQLite (no URL: the default in /data) otherwise.
    on_pg = _select_database(tmp_path / "a", True, pg)
    assert on_pg["FLATCELL_DATABASE_URL"] == PG_PROFILE_URL
    assert (tmp_path / "a" / "data" / ".postgres").exists()
    assert _select_database(tmp_path / "a", False, plain)["FLATCELL_DATABASE_URL"] \
        == PG_PROFILE_URL  # the volume remembers: no quiet switch to an empty SQLite file
    assert "FLATCELL_DATABASE_URL" not in _select_database(tmp_path / "b", False, plain)
    assert not (tmp_path / "b" / "data" / ".postgres").exists()


def test_compose_config_resolves_the_postgres_profile_where_compose_is_installed() -> None:
    probe = subprocess.run(["docker", "compose", "version"], capture_output=True, text=True,
                           timeout=30) if shutil.which("docker") else None
    if probe is None or probe.returncode != 0:
        pytest.skip("no `docker compose` here: the offline resolution above covers it")
    proc = subprocess.run(["docker", "compose", "--profile", "postgres", "config",
                           "--format", "json"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    services = json.loads(proc.stdout)["services"]
    assert set(services) == {"api", "worker", "postgres"}
    for name in ("api", "worker"):
        assert services[name]["environment"]["FLATCELL_POSTGRES_URL"] == PG_PROFILE_URL
        assert services[name]["depends_on"]["postgres"]["condition"] == "service_healthy"
        assert "$FLATCELL_POSTGRES_URL" in services[name]["entrypoint"][2]
