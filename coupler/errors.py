"""The project's exception types.

Every error a user can cause (bad file, bad F, bad scene) is an
:class:`InputError` with a one-line message; the CLI turns it into exit
code 2.  Failures inside LAMMPS surface as :class:`LammpsError`.
"""


class TwoscaleError(Exception):
    """Base class of all errors raised on purpose by granular-twoscale."""


class InputError(TwoscaleError, ValueError):
    """A user-supplied input (file, value, argument) is invalid."""


class LammpsError(TwoscaleError, RuntimeError):
    """A LAMMPS command failed; the message names the command."""


class ConvergenceError(TwoscaleError, RuntimeError):
    """A nonlinear solve did not converge."""
