"""Strict TOML -> dataclasses: each type, range and key error names file, table, key, value, allowed."""

from __future__ import annotations

from collections.abc import Callable


def test_string_for_number_names_the_range(refused: Callable[..., str]) -> None:
    """PyYAML's classic: '1e6' in quotes is a string in TOML too, and is refused with the range."""
    refused(
        """
        [material]
        ks = "1e6"
        """,
        "[material] ks = '1e6'",
        "must be a number",
        "allowed: >= 0 and <= 1e+09",
    )


def test_unknown_top_level_key_lists_allowed_keys_but_not_source(refused: Callable[..., str]) -> None:
    """The loader-set `source` is not advertised as a key the file may set."""
    message = refused('nmae = "typo"\n', "top level", "unknown key(s) nmae", "allowed keys: name, descr")
    assert "source" not in message.split("allowed keys:")[1]


def test_nan_names_the_range(refused: Callable[..., str]) -> None:
    """TOML's `nan` is a float: refused as non-finite, with the range."""
    refused("[material]\nks = nan\n", "[material] ks = nan", "finite", "allowed: >= 0 and <= 1e+09")
