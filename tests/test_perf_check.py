"""scripts/perf_check.sh: its fixed cells name existing configs, every field of the sweep once."""

from __future__ import annotations

import re
from pathlib import Path

from nvsbench.bench.config import catalog
from nvsbench.configs import CONFIG_DIR

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "perf_check.sh"


def _cells() -> list[tuple[str, str]]:
    block = re.search(r'^CELLS="\n(.*?)^"$', SCRIPT.read_text(), re.S | re.M)
    assert block is not None, "perf_check.sh has no CELLS block"
    return [tuple(line.split()) for line in block.group(1).splitlines() if line.strip()]


def test_perf_check_cells_name_existing_configs():
    cells = _cells()
    assert cells and all(len(c) == 2 for c in cells)
    for field, integ in cells:
        assert (Path(CONFIG_DIR) / "field" / f"{field}.yaml").is_file(), field
        assert (Path(CONFIG_DIR) / "integrator" / f"{integ}.yaml").is_file(), integ
    assert len(set(cells)) == len(cells)


def test_perf_check_covers_every_field_once_quadrature_an_inversion_and_the_splat():
    cells = _cells()
    fields = [f for f, _ in cells]
    assert sorted(fields) == sorted(catalog.every("field"))
    integrators = {i for _, i in cells}
    assert {"quadrature", "ours_unbiased"} <= integrators
    assert ("gaussians", "splat") in cells
