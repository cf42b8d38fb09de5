"""Scene lookup, TOML parsing, dotted overrides and the cross-field checks of load_scene."""

from __future__ import annotations

from pathlib import Path

import pytest

from cavity_env.scene import SceneError, load_scene


def test_non_utf8_file_is_invalid_toml(tmp_path: Path) -> None:
    """A Latin-1 file is refused as a SceneError naming it (it escaped as UnicodeDecodeError)."""
    path = tmp_path / "latin1.toml"
    path.write_bytes("name = 'caf\u00e9'\n".encode("latin-1"))
    with pytest.raises(SceneError, match=rf"^{path}: not valid TOML: not UTF-8 text"):
        load_scene(path)
