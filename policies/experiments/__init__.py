"""The project's experiments as importable code: each script in ``scripts/`` is a thin shell over one module here.

* :mod:`~policies.experiments.evaluate`       trained policies on the test episodes (``scripts/evaluate.py``)
* :mod:`~policies.experiments.table1`         the paper's Table I with the planning baselines (``reproduce_table1.py``)
* :mod:`~policies.experiments.prioritization` non-uniform initial information, paper Fig. 4 (``prioritization.py``)
* :mod:`~policies.experiments.transfer`       the same policy in 2-D and in MuJoCo (``transfer_eval.py``)
* :mod:`~policies.experiments.cli`            what their command lines share: flag ranges, one-line errors,
  staged output folders

Each module has ``build_parser()`` and ``main(argv)`` (the command line, called by the
script and by the tests) beside its plan / run functions.
"""
