"""Hands: a hand description (YAML over an SDF, URDF or MJCF model) and its kinematics.

``load_hand(name_or_path)`` gives a checked ``Hand`` (plain data); ``HandKinematics(hand,
fingers)`` the IK, Jacobians, M and Q of its fingers in use.
"""

from .description import DEFAULT_HAND, Finger, Hand, HandError, load_hand, packaged_hands

__all__ = ["DEFAULT_HAND", "Finger", "Hand", "HandError", "load_hand", "packaged_hands"]
