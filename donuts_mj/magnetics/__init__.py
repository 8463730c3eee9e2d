"""Magnetostatics of the SEP (issue 13): FEM model, force tables and the table law.

* :mod:`~donuts_mj.magnetics.materials`, :mod:`~donuts_mj.magnetics.geometry`,
  :mod:`~donuts_mj.magnetics.law`: pure numpy; the law reads the shipped tables
  (``data/sep_table_<mounting>.npz``) and needs no FEM library.
* :mod:`~donuts_mj.magnetics.fem`, :mod:`~donuts_mj.magnetics.studies`,
  :mod:`~donuts_mj.magnetics.tables`, :mod:`~donuts_mj.magnetics.pipeline`: the finite-element
  model (NGSolve/netgen, the optional extra ``pip install -e '.[magnetics]'``) and ``donuts magnetics``.

Derivation, materials, mountings and uncertainty: docs/sep_model.md section 6.
"""
