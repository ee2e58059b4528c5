"""Load the hand and the grasped object into a MultibodyPlant, offline.

The models ship in ``models/`` (a ROS-style package named ``sgi_drake``), so
``package://sgi_drake/sdf/<file>.sdf`` resolves without network access.
"""

from __future__ import annotations

import numpy as np

from .resources import make_parser, models_dir  # noqa: F401 (their old home: sgi_drake.models.X)


def add_hand(plant, parser=None, name: str | None = None, hand=None):
    """Add ``hand`` (a ``hands.Hand``; default the DLR/HIT Hand II) to ``plant``; returns its
    model instance.

    The palm is left free: weld its ``palm_frame`` (or give it a wrist) as needed. The
    description's extra frames are added; in a discrete plant its couplings become coupler
    constraints, unless the model file made them already (an SDF's drake:mimic).
    """
    from .hands import load_hand
    from .hands.description import add_frames

    hand = hand if hand is not None else load_hand()
    parser = parser or make_parser(plant)
    if name:
        parser.SetAutoRenaming(True)
    constraints = plant.num_constraints()
    (instance,) = parser.AddModels(hand.model)
    add_frames(plant, instance, hand.frames)
    couplings = [(finger, row) for finger in hand.fingers for row, joint in enumerate(finger.joints)
                 if joint not in finger.independent]
    made = plant.num_constraints() - constraints
    if plant.time_step() > 0 and made == 0:
        for finger, row in couplings:  # q_row = r·q_k + c, k the independent joint it follows
            k = int(np.flatnonzero(finger.coupling[row])[0])
            plant.AddCouplerConstraint(plant.GetJointByName(finger.joints[row], instance),
                                       plant.GetJointByName(finger.independent[k], instance),
                                       float(finger.coupling[row, k]), float(finger.offset[row]))
    elif plant.time_step() > 0 and made != len(couplings):
        raise ValueError(f"{hand.model}: the model couples {made} joints, its description "
                         f"{len(couplings)}: describe the same couplings as the model")
    if name:
        plant.RenameModelInstance(instance, name)
    return instance


def add_object(plant, obj, parser=None):
    """Add the grasped object; returns its model instance (body frame at the COM).

    ``obj`` is a scenario's ``ObjectSpec`` (or its ``GraspedObject``): the body is built
    from it (shape and sizes, mass, inertia, friction, convex pieces of a mesh), so the
    plant, SceneGraph, Meshcat and the hold check see the very object the GFO and the IK
    see. (``parser`` is accepted for the old signature and unused.)
    """
    from .objects.spec import GraspedObject, ObjectSpec, build_object

    if not isinstance(obj, (ObjectSpec, GraspedObject)):
        raise ValueError(f"unknown object {obj!r}: an object is built from a scenario's object block "
                         "(an ObjectSpec); the fixed cylinder.sdf and sphere.sdf are gone (#14)")
    return (obj if isinstance(obj, GraspedObject) else build_object(obj)).add_to(plant)


def __getattr__(name: str):
    """The pre-#15 constants, kept for old callers: the default hand's finger names
    (``FINGERS``) and fingertip radius (``FINGERTIP_RADIUS``), read from its description."""
    if name in ("FINGERS", "FINGERTIP_RADIUS"):
        from .hands import load_hand

        hand = load_hand()
        return hand.finger_names if name == "FINGERS" else hand.fingers[0].radius
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
