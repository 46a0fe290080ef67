"""The Hydra edge: the only code that reads ``conf/`` (with the root scripts ``train.py``,
``eval.py`` and ``match.py``, which call it).

* :mod:`.train` -- what ``train.py`` does (``run_training``, ``build_model``, ``resume_argv``).
* :mod:`.evaluate` -- what ``eval.py`` does (``run_evaluation``: a checkpoint or a baseline).
* :mod:`.match` -- what ``match.py`` does (``run_matching``, the positional command line).
* :mod:`.builders` -- from configs to objects: the data module of a ``data:`` config, a model
  evaluated on one.
* :mod:`.config_checks` -- checks across config groups, one ``ConfigError`` line each.
* :mod:`.checkpoints` -- which checkpoint a run resumes (or starts from), with which config.
* :mod:`.hydra_logging` -- the Hydra callback that prints every log line once.

Nothing in the library below (``geometry``, ``data``, ``fmap``, ``lit``, ...) imports this
package (``tests/test_import_graph.py``).
"""
