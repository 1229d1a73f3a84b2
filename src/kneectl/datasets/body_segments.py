"""Body segment parameter tables of the BMClab gait folder (``BSP_DempsterWinter.txt``,
``BSPmale_ZdeLeva.txt``) and the Popović et al. (1991) Table 1 body rescaled by them.

Used by the torque-limit study (:mod:`kneectl.evaluation.popovic`) as the plant's body: the
tracker inverts Table 1's model, the plant it drives has de Leva's segment proportions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from kneectl.plant.model import (
    BodyParams,
    table1_body,
)

PLANT_BODIES = ("deleva", "table1")


def _read_bsp(path: Path) -> dict[str, dict[str, float]]:
    """A body-segment-parameter table (tab-separated, header row, one segment per row)."""
    from kneectl.errors import InputError

    try:
        lines = [ln.split("\t") for ln in path.read_text().splitlines() if ln.strip()]
        head = [c.strip() for c in lines[0]]
        return {r[0].strip(): {h: float(v) for h, v in zip(head[2:], r[2:], strict=True)}
                for r in lines[1:]}
    except (OSError, ValueError, IndexError) as exc:
        raise InputError(f"{path}: cannot read the segment table ({exc})") from None


@dataclass(frozen=True)
class BodyScale:
    """Ratios of de Leva's (1996, male) to Dempster's (via Winter) segment parameters."""

    thigh_mass: float
    thigh_com: float
    thigh_gyration: float
    shank_foot_mass: float


def deleva_scale(data_dir: Path) -> BodyScale:
    """Segment-parameter ratios de Leva (1996) / Dempster (Winter) from the BMClab tables:
    thigh mass, centre-of-mass distance and radius of gyration; shank + foot mass."""
    from kneectl.errors import InputError

    d = data_dir / "bmclab-bmc-gait"
    dem = _read_bsp(d / "BSP_DempsterWinter.txt")
    lev = _read_bsp(d / "BSPmale_ZdeLeva.txt")
    try:
        return BodyScale(
            thigh_mass=lev["Thigh"]["Mass"] / dem["Thigh"]["Mass"],
            thigh_com=lev["Thigh"]["CM Long"] / dem["Thigh"]["CM prox"],
            thigh_gyration=lev["Thigh"]["Rg Sag"] / dem["Thigh"]["Rg CM"],
            shank_foot_mass=(lev["Shank"]["Mass"] + lev["Foot"]["Mass"])
            / dem["Foot leg"]["Mass"])
    except KeyError as exc:
        raise InputError(f"{d}: segment tables lack {exc}") from None


def deleva_body(data_dir: Path, body: BodyParams | None = None) -> BodyParams:
    """Table 1's body with its thigh and shank-foot rescaled by :func:`deleva_scale`: the body a
    tracker built on one anthropometric table meets when the leg follows another (segment
    inertia about the centre of mass scales with mass x radius of gyration squared)."""
    b = body or table1_body()
    s = deleva_scale(data_dir)
    return b.model_copy(update={
        "m_thigh_kg": b.m_thigh_kg * s.thigh_mass,
        "d_thigh_m": b.d_thigh_m * s.thigh_com,
        "j_thigh_kgm2": b.j_thigh_kgm2 * s.thigh_mass * s.thigh_gyration ** 2,
        "m_shank_kg": b.m_shank_kg * s.shank_foot_mass,
        "j_shank_kgm2": b.j_shank_kgm2 * s.shank_foot_mass})


def plant_body(data_dir: Path, name: str) -> BodyParams:
    from kneectl.errors import InputError

    if name == "table1":
        return table1_body()
    if name == "deleva":
        return deleva_body(data_dir)
    raise InputError(f"unknown plant body '{name}' (known: {', '.join(PLANT_BODIES)})")


def table1_equivalent_mass(data_dir: Path) -> tuple[float, float]:
    """Body masses (kg) for which Table 1's thigh and shank-and-foot are Dempster's fractions."""
    dem = _read_bsp(data_dir / "bmclab-bmc-gait" / "BSP_DempsterWinter.txt")
    b = table1_body()
    return b.m_thigh_kg / dem["Thigh"]["Mass"], b.m_shank_kg / dem["Foot leg"]["Mass"]
