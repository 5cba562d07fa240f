"""The project's experiments as importable code: each script in ``scripts/`` is a thin shell over one module here.

* :mod:`~policies.experiments.evaluate`       trained policies on the test episodes (``scripts/evaluate.py``)
* :mod:`~policies.experiments.table1`         the paper's Table I with the planning baselines (``reproduce_table1.py``)
* :mod:`~policies.experiments.prioritization` non-uniform initial information, paper Fig. 4 (``prioritization.py``)
* :mod:`~policies.experiments.transfer`       the same policy in 2-D and in MuJoCo (``transfer_eval.py``)
* :mod:`~policies.experiments.sweep`          a sweep file's trainings, resumable, and its results (``sweep.py``)
* :mod:`~policies.experiments.make_episodes`, :mod:`~policies.experiments.make_exploration_episodes`,
  :mod:`~policies.experiments.make_assets`   the committed episode files and assets, redrawn
* :mod:`~policies.experiments.cli`            what their command lines share: flag ranges, one-line errors,
  staged output folders, executors

Each command's module has ``main(argv)`` (the command line, called by the script, by
its installed command ``ap-<script name>`` (``pyproject.toml``) and by the tests) beside
its plan / run functions. The evaluations split their
work into picklable shards (``plan_shards``, ``run_shard``, ``merge``) run by an
executor: in this process by default, on Ray with ``--workers`` / ``--address`` from the
installed backend (:func:`cli.installed_backend`, the module ``active_perception_ray`` from
``scripts/active_perception_ray.py``; nothing here imports Ray).
"""
