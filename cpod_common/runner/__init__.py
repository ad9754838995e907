"""The runner: what puts the world, the planner and the wire to work, and what is made of the results.

The in-process lockstep simulation and the vehicles' agents, the launcher of the services, metrics and the
situation audit, Rerun recordings, evaluation, sweeps (local or on Dask), the report, the run manifest,
the access-control list of a run, the hostile insider tool and the ``cpod`` command line.

May import: every wing. Only ``services/`` (and benchmarks, tests) sit on top of it.
"""
