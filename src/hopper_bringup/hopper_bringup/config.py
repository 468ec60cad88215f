"""Where the embedded default configuration is (one YAML file for every node)."""

from __future__ import annotations

from pathlib import Path


def default_config() -> Path:
    """The embedded default configuration (installed share/, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("hopper_bringup")) / "config" / "default.yaml"
        if path.exists():
            return path
    except Exception:
        pass
    return Path(__file__).resolve().parents[1] / "config" / "default.yaml"
