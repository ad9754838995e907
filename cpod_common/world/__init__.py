"""The world: the simulated road traffic, and what each vehicle can sense of it.

Geometry, roads and routes, kinematics and pure pursuit, intentions and the driver model (with its give-way
rule), sensing and perception (a vehicle's map, merged maps, ``perceived_objects``), the visibility along
routes, the scenario files (:mod:`.scenarios`, which keep the ``[planner]`` table as data for the planner to
read), the V2V channel's model (:mod:`.link_model`) and the world's truth (:mod:`.truth`).

May import: itself, and of the wire only :mod:`cpod_common.wire.messages` (the types a sensor fills in).
It knows nothing of the planner or of the runner.
"""
