"""Where the repository's data folders are (models, scenarios, campaigns)."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = REPO_ROOT / "models"
SCENARIOS_DIR = REPO_ROOT / "scenarios"
CAMPAIGNS_DIR = REPO_ROOT / "campaigns"

AIRFRAMES = ("pixhawk_quad", "tilted_hex", "wrench_quad")


def airframe_xml(name: str) -> Path:
    """Path of ``models/<name>/<name>.xml``, or of a user's MJCF file when ``name`` is one (the
    scenario resolved it, README "Airframes"); a clear error for anything else."""
    from uav_mj.errors import ConfigError

    if name not in AIRFRAMES:
        if name.lower().endswith(".xml") and Path(name).is_file():
            return Path(name)
        raise ConfigError(
            f"unknown airframe {name!r}; expected one of {', '.join(AIRFRAMES)}", key="airframe"
        )
    path = MODELS_DIR / name / f"{name}.xml"
    if not path.exists():
        raise ConfigError(f"model file {path} is missing", key="airframe")
    return path
