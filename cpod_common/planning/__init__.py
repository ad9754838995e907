"""The planning: the ego's decisions (acceleration, and whether to buy the IOV's map).

The generic POMDP solver (:mod:`.pomdp`: DESPOT and its benchmark problems), the road context, the belief
tracker, the IOV rule, the CPoD model and its compiled kernels, the occlusion hypotheses, the planner's
config (:mod:`.planner_config`, which reads a scenario's ``[planner]`` table) and the ego agent.

May import: itself, :mod:`cpod_common.world`, and of the wire only :mod:`cpod_common.wire.messages`.
"""
