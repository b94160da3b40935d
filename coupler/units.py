"""The unit convention (docs/theory.md, Units), one home for unit strings and HDF5 ``units``.

SI throughout; 2D quantities are per unit thickness (1 m): stresses in Pa
(N/m of force per m of length), forces in N/m, kn in N/m².  Every HDF5
dataset the project writes carries its unit as the attribute ``units``
(dimensionless data: "1"; integer counts and indices: "1" as well).
"""

from __future__ import annotations

PA = "Pa"  #: stress, pressure, tangent, energy density (2D per unit thickness)
METRE = "m"
SECOND = "s"
RADIAN = "rad"
ONE = "1"  #: dimensionless: F, e_k, load factors, counts, indices
NEWTON_PER_METRE = "N/m"  #: 2D force per unit thickness (contact, nodal, footing forces)
JOULE_PER_METRE = "J/m"  #: 2D work per unit thickness (a contact's dissipated work)
KG_PER_M3 = "kg/m^3"
M_PER_S2 = "m/s^2"


def force_unit(dimension: int) -> str:
    """Unit of a contact force: N/m per unit thickness in 2D, N in 3D."""
    return NEWTON_PER_METRE if dimension == 2 else "N"


def stiffness_unit(dimension: int) -> str:
    """Unit of the contact stiffness kn: N/m² in 2D (N/m of force per m of overlap), N/m in 3D."""
    return "N/m^2" if dimension == 2 else "N/m"


def stress_scale(largest: float) -> tuple[float, str]:
    """(divisor, label) to plot stresses of magnitude ``largest`` [Pa] in kPa or MPa."""
    return (1e6, "MPa") if abs(largest) >= 1e6 else (1e3, "kPa")


def create_dataset(group, name: str, data, units: str, **kwargs):
    """``group.create_dataset(name, data=data, **kwargs)`` with the attribute ``units``."""
    ds = group.create_dataset(name, data=data, **kwargs)
    ds.attrs["units"] = units
    return ds


def datasets_without_units(path) -> list[str]:
    """Names of the datasets in the HDF5 file ``path`` that have no ``units`` attribute."""
    import h5py

    missing = []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and "units" not in obj.attrs:
            missing.append(name)

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return missing
