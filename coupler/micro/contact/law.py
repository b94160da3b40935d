"""The contact law of an RVE as data: its sub-models, their parameters with units, validation,
and the LAMMPS lines that compute the same law.

A law is composed of sub-models, as LAMMPS's GRANULAR package composes a contact:
one **normal** model (today ``harmonic``: docs/theory.md (6)-(7)), and slots for a
**tangential** model (a spring and a Coulomb slider, with one history value per
contact in 2D) and a **rolling** model, which the frictional contacts will fill
(:data:`TANGENTIAL`, :data:`ROLLING`, empty for now).  Each sub-model declares the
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

from dataclasses import dataclass

from coupler.errors import InputError
from coupler.micro.contact import harmonic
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
#: tangential sub-models (spring k_t and Coulomb slider mu, one history value per contact
#: in 2D): the slot of the frictional contacts
TANGENTIAL: dict[str, SubModel] = {}
#: rolling-resistance sub-models: the slot of the frictional contacts
ROLLING: dict[str, SubModel] = {}


@dataclass(frozen=True)
class ContactLaw:
    """The contact law of an RVE.

    Attributes
    ----------
    kn : float
        Normal stiffness [2D: N/m^2 (force per unit thickness per unit overlap); 3D: N/m].
    normal : str
        The normal sub-model (:data:`NORMAL`).
    """

    kn: float
    normal: str = "harmonic"

    def __post_init__(self):
        if self.normal not in NORMAL:
            raise InputError(
                f"unknown normal contact model {self.normal!r}; choose one of {', '.join(NORMAL)}"
            )
        object.__setattr__(self, "kn", check_kn(self.kn, source="contact law"))

    @classmethod
    def from_rve(cls, rve, kn: float | None = None) -> ContactLaw:
        """The law of ``rve`` (its ``kn``), with ``kn`` overriding the file's if given."""
        return cls(kn=rve.kn if kn is None else kn)

    @property
    def submodels(self) -> tuple[SubModel, ...]:
        """The sub-models, normal first."""
        return (NORMAL[self.normal],)

    @property
    def frictional(self) -> bool:
        """Whether a sub-model acts tangentially (none yet)."""
        return any(m.kind != "normal" for m in self.submodels)

    def history_size(self, dimension: int = 2) -> int:
        """Per-contact history values of the law (the sum over its sub-models)."""
        return sum(m.history for m in self.submodels)

    def as_dict(self) -> dict:
        """The law as JSON-ready values (run.json, results)."""
        return {"normal": self.normal, "kn": self.kn}

    # ------------------------------------------------------------- LAMMPS
    def lammps_pair_coeff(self) -> str:
        """The ``pair_coeff`` arguments of ``pair_style granular`` for this law.

        The harmonic normal spring is GRANULAR's ``hooke`` with zero damping
        coefficient; ``tangential linear_nohistory 0.0 0.0`` switches the tangential
        force off (``tangential none`` and ``damping none`` are refused, zero
        coefficients are accepted; docs/lammps_engine.md).
        """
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
