"""The contact: its law and its identity, each written once.

* :mod:`~coupler.micro.contact.law` -- :class:`ContactLaw`: the sub-models of a contact
  (normal today; tangential and rolling slots), their parameters with units, validation,
  the LAMMPS ``pair_style``/``pair_coeff`` lines of the same law;
* :mod:`~coupler.micro.contact.harmonic` -- the harmonic normal sub-model's arithmetic
  (overlap, energy, force, stiffness) as scalar inline kernels that every engine's loops
  call;
* :mod:`~coupler.micro.contact.keys` -- the identity of a contact (i, j, n), its canonical
  orientation and order, set comparison and the carrying of per-contact history;
* :mod:`~coupler.micro.contact.record` -- :class:`Contacts`, the one per-contact record
  (pairs, images, branches, overlaps; forces once a law is applied).

A tangential sub-model (spring and Coulomb slider with one history value per contact in
2D) goes into this package as ``tangential.py`` beside ``harmonic.py``, registered in
``law.TANGENTIAL``; its history travels keyed by :mod:`keys`.
"""

from coupler.micro.contact.law import ContactLaw

__all__ = ["ContactLaw"]
