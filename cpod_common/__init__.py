"""cpod: cooperative perception on demand, in wings by layer (docs/architecture.md).

- :mod:`cpod_common.wire`: what travels between the processes and how: the messages, their keys, signing,
  rejections, the Zenoh transport, the router, the roster of identities, liveliness;
- :mod:`cpod_common.world`: the simulated world: geometry, roads, kinematics, intentions, the driver model,
  sensing, perception, the scenario files, the V2V link's channel model, the world's truth;
- :mod:`cpod_common.planning`: the ego's planner: the POMDP solver (DESPOT), road context, belief tracker,
  IOV rule, the CPoD model and its kernels, occlusion hypotheses, the planner's config, the ego agent;
- :mod:`cpod_common.runner`: what runs it all: the in-process simulation, the agents, the launcher, metrics,
  recording, evaluation, sweeps, the report and the ``cpod`` command line.

Who may import whom (tests/test_wings.py holds it): ``wire`` imports no other wing; ``world`` only
``wire.messages`` (the types it senses into); ``planning`` only ``world`` and ``wire.messages``; ``runner``
and ``services/`` anything. Every wing may import the two helpers at this package's root, which import
nothing of cpod: :mod:`~cpod_common.command_line` and :mod:`~cpod_common.out_folder`.
"""
