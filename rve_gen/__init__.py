"""RVE generation: grain size distributions, periodic packings, fabric."""
