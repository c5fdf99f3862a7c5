"""The product's imports keep to their floors (tools/import_graph.py): the real tree passes,
and a tree with an upward import, a cycle or a unit without a floor fails, naming it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tools" / "import_graph.py"


def _run(root: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--root", str(root)],
        capture_output=True,
        text=True,
        check=False,
    )


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for pkg in ("autolabel", "schemas", "workers", "server"):
        (tmp_path / pkg).mkdir(parents=True, exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def test_the_product_keeps_to_its_floors() -> None:
    result = _run(ROOT)
    assert result.returncode == 0, result.stderr
    assert "no cycle, no import up the floors" in result.stdout
    assert "autolabel.io -> " in result.stdout


def test_a_clean_tree_passes(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "autolabel/grid.py": "",
            "autolabel/elements.py": "from autolabel.grid import X\n",
            "autolabel/io/__init__.py": "from . import reader\n",
            "autolabel/io/reader.py": "from autolabel import elements\n",
        },
    )
    result = _run(root)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize(
    ("files", "error"),
    [
        (  # io must not reach up to the simulator, even from inside a function
            {
                "autolabel/io/__init__.py": "def f():\n    from autolabel.sim.lidar import L\n",
                "autolabel/sim/__init__.py": "",
                "autolabel/sim/lidar.py": "",
            },
            "upward import autolabel.io -> autolabel.sim: autolabel.io -> autolabel.sim.lidar",
        ),
        (  # two modules of one unit importing each other (relative imports resolved)
            {
                "autolabel/tracing/__init__.py": "",
                "autolabel/tracing/a.py": "from .b import B\n",
                "autolabel/tracing/b.py": "from autolabel.tracing.a import A\n",
            },
            "module cycle: autolabel.tracing.a <-> autolabel.tracing.b",
        ),
        (  # the workers may import the server, never the other way
            {
                "server/app.py": "from workers.queue import enqueue\n",
                "workers/queue.py": "",
                "workers/runner.py": "import server.app\n",
            },
            "upward import server -> workers: server.app -> workers.queue",
        ),
        ({"autolabel/newthing.py": ""}, "unit autolabel.newthing has no floor in FLOORS"),
    ],
)
def test_a_broken_floor_is_named(tmp_path: Path, files: dict[str, str], error: str) -> None:
    result = _run(_tree(tmp_path, files))
    assert result.returncode == 1
    assert error in result.stderr, result.stderr
