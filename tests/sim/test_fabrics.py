from __future__ import annotations

import mujoco
import pytest

from sim.fabrics import FABRICS, fabric
from sim.scene import build_mjcf


def test_table_3_mapping_keeps_the_paper_order() -> None:
    d = {code: f.bending_rigidity for code, f in FABRICS.items()}
    assert d["I"] > d["II"] > d["IV"] > d["III"]  # thick/stiff … thin
    assert fabric("I").mass_kg == pytest.approx(0.26 * 0.35**2)
    assert fabric("I").sim_young_pa == pytest.approx(5e6)
    with pytest.raises(ValueError, match="unknown fabric type 'V'"):
        fabric("V")


@pytest.mark.parametrize("code", list(FABRICS))
def test_every_fabric_compiles_with_the_cloth_and_both_arms(code: str) -> None:
    model = mujoco.MjModel.from_xml_string(build_mjcf(fabric(code)))
    assert model.nflex == 1 and model.flex_vertnum[0] == 15 * 15
    assert model.nmocap == 2 + 2 * 7  # two pads, two arms of base + six links
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
