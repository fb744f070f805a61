"""swimbench.bench: ``swimbench bench``, every trial of an experiment config, in parallel and
resumable.

A config (:mod:`.config`) expands into *jobs* (:mod:`.plan`):

1. ``fourier``: the Fourier-N optima of every problem (swimmer x task), N over the harmonic sweep
   and the Optimal-N gait; each N is warm-started from N-1, so the return never drops with N;
2. ``ceiling``: the free-form optimal-control ceiling, warm-started from those optima;
3. ``evaluate``: the BFG and Optimal-N gaits replayed in the environment (the table's no-learning
   columns);
4. ``learn``: one learning run per method, action range and seed (:func:`swimbench.rl.train.train`);
5. ``ceiling-check``: once a problem's runs are done, the ceiling is set against the best policy;
   if a policy beat it, the ceiling was a local optimum and is solved again, warm-started from that
   policy's actions too.
6. with a ``[robustness]`` section: ``learn`` jobs of the track's learners trained with domain
   randomisation, and ``robustness`` jobs, each one method's (controller's, or one trial's)
   held-out episodes under one perturbation setting (:mod:`.plan`, :func:`.jobs._robustness`).

Jobs run in worker processes (:mod:`.backends`: spawned local processes, one torch thread each and
pinned one per core, or Ray tasks; :mod:`.jobs` is what a worker does), optimisations first, at
most ``workers`` at a time, each as soon as the jobs it needs are done (:mod:`.schedule`, which
also starts compatible learn jobs together as one batched population:
:func:`swimbench.rl.train.train_population`). A job is done when its output file
exists; every output is written atomically, so a rerun after a crash or Ctrl-C skips exactly the
finished jobs, and a learning run that was cut off resumes from its last checkpoint. The results
directory's layout is :mod:`.layout`; :mod:`.runner` ties it together behind ``swimbench bench``.

The time estimate printed before the start comes from measured speeds (:mod:`.estimate`).

The folders are the dependency graph: this package drives :mod:`swimbench.optim` and
:mod:`swimbench.rl`; its :mod:`.config` and :mod:`.layout` are the results format that
:mod:`swimbench.reports` reads, and they import nothing but the core.
"""
