from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import toy_plugins  # noqa: E402

from kinehull.registry import Registry, load_registry  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def registry() -> Registry:
    """Built-in plugins plus the test's own toy plugin module."""
    return load_registry((toy_plugins,))


TOY_PIPELINE = """
[pipeline]
name = "toy"

[nodes.source]
kind = "source"
plugin = "toy-spheres"
params = { frames = 2 }

[nodes.hull]
kind = "hull"
plugin = "voxel-carving"
inputs = { sequence = "source.sequence" }
params = { resolution = 24 }

[nodes.volume]
kind = "evaluator"
plugin = "toy-volume"
inputs = { hull = "hull.hull" }

[nodes.export]
kind = "exporter"
plugin = "hull-ply"
inputs = { hull = "hull.hull" }
"""


@pytest.fixture
def toy_pipeline_file(tmp_path: Path) -> Path:
    p = tmp_path / "toy.toml"
    p.write_text(TOY_PIPELINE)
    return p


@pytest.fixture(scope="session")
def docs_pages(tmp_path_factory):
    """The docs' page sessions (tests/docs_runner.py), shared by the docs and tutorial tests."""
    import docs_runner

    yield docs_runner.open_sessions(tmp_path_factory.mktemp("docs"))
    docs_runner.close_sessions()
