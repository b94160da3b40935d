"""The contact law of an RVE as data: its sub-models, their parameters with units, validation,
and the LAMMPS lines that compute the same law.

A law is composed of sub-models, as LAMMPS's GRANULAR package composes a contact:
one **normal** model (today ``harmonic``: docs/theory.md (6)-(7)), a **tangential**
model (``linear``: a spring and a Coulomb slider, one history value per contact in 2D;
docs/theory.md §8) and a **rolling** model (``sds``: a spring and a slider on the relative
rolling, one history value in 2D; :mod:`~coupler.micro.contact.rolling`), the last two
optional (:data:`TANGENTIAL`, :data:`ROLLING`).  Each sub-model declares the
parameters it takes, the per-contact history it keeps (:attr:`ContactLaw.history_size`,
keyed by the contact identity of :mod:`coupler.micro.contact.keys`) and its LAMMPS
keywords; its arithmetic lives in one module of scalar inline kernels
(``harmonic.py``).  The kernels receive the law's parameters as plain floats, and the
kinematics and sub-models are fixed when a kernel is compiled, not through closures.

Where the values come from: ``kn`` is an attribute of the RVE file
(``coupler/rve.py``), which ``--kn`` and a scene's ``[material] kn`` override
(:meth:`ContactLaw.from_rve`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coupler.errors import InputError
from coupler.micro.contact import harmonic, rolling, tangential
from coupler.rve_model import check_kn


@dataclass(frozen=True)
class SubModel:
    """One sub-model of a contact law.

    Attributes
    ----------
    name : str
        What a scene calls it (``harmonic``).
    kind : str
        "normal", "tangential" or "rolling".
    parameters : dict
        Parameter name -> unit (2D), in the order LAMMPS takes them.
    history : int
        Per-contact history values in 2D.
    module : object
        The module of its scalar kernels.
    lammps : str
        The LAMMPS GRANULAR keyword of the same model.
    """

    name: str
    kind: str
    parameters: dict
    history: int
    module: object
    lammps: str


NORMAL = {
    "harmonic": SubModel(
        "harmonic", "normal", {"kn": "N/m^2"}, harmonic.HISTORY, harmonic, "hooke"
    ),
}
#: tangential sub-models: the linear spring k_t with a Coulomb slider mu (docs/theory.md §8),
#: one history value per contact in 2D
TANGENTIAL = {
    "linear": SubModel(
        "linear",
        "tangential",
        {"kt": "N/m^2", "mu": "1"},
        tangential.HISTORY,
        tangential,
        "linear_history",
    ),
}
#: the tangential stiffness where a frictional law gives none: k_t = KT_OVER_KN kn (a usual
#: choice for discs; YADE's FEMxDEM takes 0.8, PBC3D 0.63-1)
KT_OVER_KN = 0.5
#: the largest friction coefficient accepted (the extremes battery goes to 10)
MU_MAX = 100.0
#: the range of k_t / k_n accepted
KT_RATIO = (1e-6, 1e3)
#: rolling-resistance sub-models: the spring k_r and slider mu_r on the relative rolling
#: ``R_eff (dth_i - dth_j)`` (LAMMPS ``rolling sds KR 0 MUR``), one history value in 2D;
#: so far only the path driver (``twoscale contact path --rolling``) computes it
ROLLING = {
    "sds": SubModel("sds", "rolling", {"kr": "N/m^2", "mur": "1"}, rolling.HISTORY, rolling, "sds"),
}


def _check_number(value, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{where} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class ContactLaw:
    """The contact law of an RVE.

    Attributes
    ----------
    kn : float
        Normal stiffness [2D: N/m^2 (force per unit thickness per unit overlap); 3D: N/m].
    normal : str
        The normal sub-model (:data:`NORMAL`).
    mu : float
        Coulomb friction coefficient [-]; 0: frictionless (no tangential sub-model).
    kt : float or None
        Tangential stiffness [2D: N/m^2]; None: ``KT_OVER_KN kn`` where ``mu > 0``.
    kr : float
        Rolling stiffness [2D: N/m^2]; 0: no rolling resistance.
    mur : float
        Rolling friction coefficient [-] (the rolling torque is at most ``mur fn R_eff``);
        with ``kr > 0`` it must be above 0, and the law frictional.
    """

    kn: float
    normal: str = "harmonic"
    mu: float = 0.0
    kt: float | None = None
    kr: float = 0.0
    mur: float = 0.0

    def __post_init__(self):
        if self.normal not in NORMAL:
            raise InputError(
                f"unknown normal contact model {self.normal!r}; choose one of {', '.join(NORMAL)}"
            )
        kn = check_kn(self.kn, source="contact law")
        object.__setattr__(self, "kn", kn)
        mu = _check_number(self.mu, "mu (friction coefficient)")
        if not 0.0 <= mu <= MU_MAX:
            raise InputError(f"mu (friction coefficient) must be in [0, {MU_MAX:g}], got {mu!r}")
        object.__setattr__(self, "mu", mu)
        if self.kt is None:
            kt = KT_OVER_KN * kn if mu > 0.0 else 0.0
        else:
            kt = _check_number(self.kt, "kt (tangential stiffness)")
            lo, hi = KT_RATIO
            if mu > 0.0 and not lo * kn <= kt <= hi * kn:
                raise InputError(
                    f"kt (tangential stiffness) must be between {lo:g} and {hi:g} times kn = "
                    f"{kn:g} for a frictional law, got {kt!r}"
                )
            if kt < 0.0:
                raise InputError(f"kt (tangential stiffness) must be >= 0, got {kt!r}")
        object.__setattr__(self, "kt", float(kt))
        self._check_rolling()

    def _check_rolling(self) -> None:
        kr = _check_number(self.kr, "kr (rolling stiffness)")
        mur = _check_number(self.mur, "mur (rolling friction coefficient)")
        object.__setattr__(self, "kr", kr)
        object.__setattr__(self, "mur", mur)
        if kr == 0.0 and mur == 0.0:
            return
        lo, hi = KT_RATIO
        if not lo * self.kn <= kr <= hi * self.kn:
            raise InputError(
                f"kr (rolling stiffness) must be between {lo:g} and {hi:g} times kn = "
                f"{self.kn:g}, got {kr!r}"
            )
        if not 0.0 < mur <= MU_MAX:
            raise InputError(
                f"mur (rolling friction coefficient) must be above 0 and at most {MU_MAX:g}, "
                f"got {mur!r}"
            )
        if not self.frictional:
            raise InputError("rolling resistance needs a frictional law (mu > 0, kt > 0)")

    @classmethod
    def from_rve(cls, rve, kn: float | None = None, **friction) -> ContactLaw:
        """The law of ``rve`` (its ``kn``), with ``kn`` overriding the file's if given and
        ``friction`` (``mu``, ``kt``) the frictional sub-model's parameters."""
        return cls(kn=rve.kn if kn is None else kn, **friction)

    @property
    def tangential(self) -> str | None:
        """The tangential sub-model (:data:`TANGENTIAL`), None for a frictionless law."""
        return "linear" if self.frictional else None

    @property
    def rolling(self) -> str | None:
        """The rolling sub-model (:data:`ROLLING`), None without rolling resistance."""
        return "sds" if self.kr > 0.0 else None

    @property
    def submodels(self) -> tuple[SubModel, ...]:
        """The sub-models, normal first."""
        out = [NORMAL[self.normal]]
        if self.frictional:
            out.append(TANGENTIAL["linear"])
        if self.rolling:
            out.append(ROLLING[self.rolling])
        return tuple(out)

    @property
    def frictional(self) -> bool:
        """Whether a sub-model acts tangentially (``mu > 0`` with ``kt > 0``)."""
        return self.mu > 0.0 and self.kt > 0.0

    def history_size(self, dimension: int = 2) -> int:
        """Per-contact history values of the law (the sum over its sub-models)."""
        return sum(m.history for m in self.submodels)

    def as_dict(self) -> dict:
        """The law as JSON-ready values (run.json, results)."""
        out = {"normal": self.normal, "kn": self.kn}
        if self.frictional:
            out.update(tangential="linear", kt=self.kt, mu=self.mu)
        if self.rolling:
            out.update(rolling=self.rolling, kr=self.kr, mur=self.mur)
        return out

    # ------------------------------------------------------------- LAMMPS
    def lammps_pair_coeff(self) -> str:
        """The ``pair_coeff`` arguments of ``pair_style granular`` for this law.

        The harmonic normal spring is GRANULAR's ``hooke`` with zero damping
        coefficient.  Frictionless: ``tangential linear_nohistory 0.0 0.0`` switches the
        tangential force off (``tangential none`` and ``damping none`` are refused, zero
        coefficients are accepted; docs/lammps_engine.md).  Frictional:
        ``tangential linear_history KT 0.0 MU`` with ``damping mass_velocity`` at zero
        coefficient, so that the stored history is exactly ``-F_t / k_t``
        (docs/notes/friction.md, "Friction with history").  Rolling resistance:
        ``rolling sds KR 0.0 MUR`` (zero damping).
        """
        if self.frictional:
            roll = f"rolling sds {self.kr!r} 0.0 {self.mur!r} " if self.rolling else ""
            return (
                f"* * hooke {self.kn!r} 0.0 tangential linear_history {self.kt!r} 0.0 "
                f"{self.mu!r} {roll}damping mass_velocity"
            )
        return f"* * hooke {self.kn!r} 0.0 tangential linear_nohistory 0.0 0.0 damping velocity"

    def lammps_pair(self, style: str = "granular") -> dict:
        """``{"pair_style": ..., "pair_coeff": ...}``: the two LAMMPS lines' arguments that
        compute this law, for a template's ``{{pair_style}}`` and ``{{pair_coeff}}``.

        ``style`` "granular" (``pair_style granular``: its pair/local data carry branch
        vectors) or "gran/hooke" (the same frictionless spring, whose force loop takes
        about half the time; no pair/local branch vectors).
        """
        if style == "granular":
            return {"pair_style": "granular", "pair_coeff": self.lammps_pair_coeff()}
        if style == "gran/hooke":
            if self.frictional:
                raise InputError("pair_style gran/hooke has no history: not this law")
            return {"pair_style": f"gran/hooke {self.kn!r} 0.0 0.0 0.0 0.0 0", "pair_coeff": "* *"}
        raise ValueError(f"unknown LAMMPS pair style {style!r}")
