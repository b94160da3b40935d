"""What the speed/accuracy trade-off measures (docs/study.md): the quantities and FD steps.

Shared by :mod:`workflows.studies.tradeoff` (measures),
:mod:`workflows.studies.tradeoff_report` (tables) and
:mod:`workflows.studies.tradeoff_plots` (figures), so none of them imports another's
constants.
"""

MODULI = {
    "A1111": (0, 0, 0, 0),
    "A2222": (1, 1, 1, 1),
    "A1122": (0, 0, 1, 1),
    "A1212": (0, 1, 0, 1),
}
QUANTITIES = ("s11", "s22", "s12_shear", *MODULI)
FD_STEPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
FD_HEADLINE = 1e-6
