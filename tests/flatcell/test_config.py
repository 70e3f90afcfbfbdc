from __future__ import annotations

from pathlib import Path

import pytest

from flatcell.config import Settings


def test_defaults_put_sqlite_under_the_data_dir(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FLATCELL_DATABASE_URL", raising=False)
    s = Settings(_env_file=None, data_dir=Path("/srv/fc"))  # type: ignore[call-arg]
    assert s.database_url == "sqlite:////srv/fc/flatcell.db"
    assert (s.image_size, s.api_port) == (256, 8000)


def test_environment_overrides(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLATCELL_CANDIDATE_SPACING_PX", "8")
    monkeypatch.setenv("FLATCELL_DATABASE_URL", "postgresql+psycopg://u@db/flatcell")
    s = Settings(_env_file=None)  # type: ignore[call-arg]
    assert s.candidate_spacing_px == 8
    assert s.database_url.startswith("postgresql")


def test_bad_values_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLATCELL_IMAGE_SIZE", "4")
    with pytest.raises(ValueError, match="image_size"):
        Settings(_env_file=None)  # type: ignore[call-arg]
