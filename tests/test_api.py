"""The public API: a curated __all__, a version, type information."""

from __future__ import annotations

from pathlib import Path

import limbtrack


def test_every_public_name_exists():
    assert all(hasattr(limbtrack, name) for name in limbtrack.__all__)
    assert len(limbtrack.__all__) == len(set(limbtrack.__all__))


def test_version_and_typed_marker():
    assert limbtrack.__version__.count(".") == 2
    assert (Path(limbtrack.__file__).parent / "py.typed").is_file()


def test_shipped_urdfs_are_found():
    from limbtrack.catalog import SHIPPED, find_urdf

    for name in SHIPPED:
        assert find_urdf(name).read_text().lstrip().startswith("<?xml")
