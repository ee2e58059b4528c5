"""Objects: what SGI knows of the grasped object, only through local surface queries.

``charts`` (the contact coordinates a chart maps to contact frames), ``analytic``
(cylinder, sphere, ellipsoid, capsule, rounded box), ``mesh`` (triangle meshes with fitted
local patches, convex pieces for collision) and ``spec`` (the scenario's ``object:`` block →
the ``GraspedObject`` every part of the package builds from).
"""
