"""The paper's Table 3 fabrics mapped to MuJoCo flex parameters.

| paper | simulator |
|---|---|
| ρ area density (kg/m²) | flexcomp mass = ρ × 0.35² m² |
| T thickness (mm) | elasticity thickness (m) |
| E Young's modulus (MPa) | elasticity young = E × YOUNG_SCALE |
| G shear rigidity (N/mm) | not representable: the 2D flex is an isotropic SVK shell whose shear
|                         | modulus follows from E and ν; ν stays 0.3. G is kept for the record. |

YOUNG_SCALE maps Type I (17.31 MPa) to 5 MPa, the value measured to give cotton-like bending on a
15×15 grid (reference notes: 5e7 springs back flat, 5e6 drapes like cotton). A coarse mesh
over-stiffens bending, hence a modulus below the textile's. The ratios between types survive:
bending rigidity D = E·T³/(12(1−ν²)) keeps Type II softest and Types III/IV far softer
than Type I, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

CLOTH_SIDE_M = 0.35
YOUNG_SCALE = 5.0e6 / 17.31e6
POISSON = 0.3


@dataclass(frozen=True)
class Fabric:
    code: str
    material: str
    area_density_kg_m2: float
    thickness_mm: float
    shear_rigidity_n_mm: float
    young_modulus_mpa: float

    @property
    def mass_kg(self) -> float:
        return self.area_density_kg_m2 * CLOTH_SIDE_M**2

    @property
    def sim_young_pa(self) -> float:
        return self.young_modulus_mpa * 1e6 * YOUNG_SCALE

    @property
    def sim_thickness_m(self) -> float:
        return self.thickness_mm * 1e-3

    @property
    def bending_rigidity(self) -> float:
        """D = E t³ / (12 (1 − ν²)) of the simulated shell, N·m."""
        return self.sim_young_pa * self.sim_thickness_m**3 / (12 * (1 - POISSON**2))


FABRICS: dict[str, Fabric] = {
    f.code: f
    for f in (
        Fabric("I", "cotton", 0.26, 0.28, 0.39, 17.31),
        Fabric("II", "cotton", 0.24, 0.27, 0.64, 6.60),
        Fabric("III", "cotton", 0.08, 0.14, 0.47, 22.80),
        Fabric("IV", "linen", 0.13, 0.18, 0.68, 14.96),
    )
}


def fabric(code: str) -> Fabric:
    try:
        return FABRICS[code]
    except KeyError:
        raise ValueError(f"unknown fabric type {code!r}; use one of {list(FABRICS)}") from None
