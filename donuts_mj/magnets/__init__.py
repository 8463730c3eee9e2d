"""The SEP magnets as the simulator applies them each step: the force law (``law``), the fast
neighbour-list field (``field``), the capacitor-bank pulse scheduler (``bank``) and the compiled
kernels (``_kernels``, ``_numba``)."""
