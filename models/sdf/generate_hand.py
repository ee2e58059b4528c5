"""Write dlr_hit_hand_ii.sdf from the tables of the DLR/HIT Hand II spec.

Run from the repository root: ``python models/sdf/generate_hand.py``. The generated
SDF is committed; this script documents where each number comes from and keeps the
five identical fingers identical.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

HALF_PI = math.pi / 2

# Spec §2: finger base poses in the hand frame (xyz [m], rpy [rad], S1 2010/11).
FINGER_BASES = {
    "thumb": ((0.062569057, 0.044544548, 0.080044647), (0.225804, -1.083656, 0.411360)),
    "index": ((-0.002529881, 0.036800135, 0.108743545), (3.054326, -HALF_PI, 0.0)),
    "middle": ((-0.0037, 0.01, 0.119043545), (math.pi, -HALF_PI, 0.0)),
    "ring": ((-0.002529881, -0.016800135, 0.114043545), (-3.054326, -HALF_PI, 0.0)),
    "little": ((0.000971571, -0.043396306, 0.095043545), (-2.967060, -HALF_PI, 0.0)),
}

# Spec §3 (limits, rad) and §5 (proposed efforts, N·m; velocity 3.14 rad/s from S3).
JOINT_LIMITS = {
    "j0": (-0.261799, 0.261799, 1.0),
    "j1": (0.0, 1.483530, 1.05),
    "j2": (0.0, 1.134464, 0.75),  # the coupled PIP actuator drives J2 and J3
    "j3": (0.0, 1.134464, 0.0),  # no actuator: driven through the wire
}
VELOCITY_LIMIT = 3.14

# Spec §4: mass [kg], COM [m] and inertia about the COM [kg·m²] in the link frames.
KNUCKLE_INERTIAL = (0.0176, (0.0, 0.0, 0.0), (1.345e-6, 1.987e-6, 1.042e-6, 0.0, 0.0, 0.0))
PROXIMAL_INERTIAL = (
    0.044370598,
    (0.0301645, -0.0010131, 0.0005081),
    (4.50228e-6, 8.66110e-6, 10.10599e-6, -0.448094e-6, -0.259885e-6, -0.005788e-6),
)
MEDIAL_INERTIAL = (
    0.027110192,
    (0.0057272, -0.0016164, -0.0011568),
    (2.18291e-6, 3.29004e-6, 3.46923e-6, 0.155073e-6, -0.035988e-6, 0.007577e-6),
)
DISTAL_INERTIAL = (
    0.018179709,
    (-0.0008335, 0.0061008, 0.0017728),
    (1.85295e-6, 0.77620e-6, 1.89458e-6, 0.065963e-6, -0.027645e-6, 0.191790e-6),
)
PALM_MASS = 0.96  # spec §4: 1.5 kg hand − 5 × (0.0897 + 0.0176) kg of fingers (A).

# Spec §6: primitive geometry (A), in the link frames of §3.
PALM_BOX = ((0.0, -0.004, 0.0475), (0.066, 0.104, 0.095))
THENAR_BOX = ((0.054, 0.0385, 0.0575), (0.042, 0.047, 0.055))
KNUCKLE_BOX = ((-0.0125, 0.0, 0.0), (0.025, 0.021, 0.024))
# (§6's proximal box, centre and size: (0.0275, −0.002, 0), (0.055, 0.030, 0.023).)
# Assumed here (not in the spec): the phalanges are rounded, not boxes. The proximal link
# is the §6 box rounded to a stadium of the same widths: two capsules along x, radius
# 11.5 mm (half the 23 mm lateral width z), centred at y = −2 ± 3.5 mm so that together
# they span the 30 mm palmar–dorsal extent y, with hemispherical ends at x = 0 and 55 mm
# (the box's length). Its lateral width, which sets the gap between neighbouring fingers,
# is the spec's 23 mm; only the box's edges and corners are gone. The medial and distal
# links are capsules already (§6).
PROXIMAL_CAPSULES = (0.0115, 0.055 - 2 * 0.0115, ((0.0275, -0.0055, 0.0), (0.0275, 0.0015, 0.0)))
MEDIAL_CAPSULE = (0.010, 0.025)  # radius, length along +x from the J2→J3 origin
# The fingertip: a sphere of radius 10.5 mm centred 16 mm along the distal y axis
# (the end cap of the distal capsule; its surface reaches 26.5 mm, the mesh 26.6 mm).
FINGERTIP_RADIUS = 0.0105
FINGERTIP_CENTER = (0.0, 0.016, 0.0)


def _fmt(values) -> str:
    return " ".join(f"{v:.15g}" for v in values)


def _box_inertia(mass: float, size) -> tuple[float, float, float]:
    a, b, c = size
    return (mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12)


def _inertial(mass, com, inertia) -> str:
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return f"""      <inertial>
        <pose>{_fmt(com)} 0 0 0</pose>
        <mass>{mass:.9g}</mass>
        <inertia>
          <ixx>{ixx:.9g}</ixx><iyy>{iyy:.9g}</iyy><izz>{izz:.9g}</izz>
          <ixy>{ixy:.9g}</ixy><ixz>{ixz:.9g}</ixz><iyz>{iyz:.9g}</iyz>
        </inertia>
      </inertial>
"""


def _shape(kind: str, name: str, pose, geometry: str, color: str) -> str:
    material = f"        <material><diffuse>{color}</diffuse></material>\n" if kind == "visual" else ""
    return f"""      <{kind} name="{name}">
        <pose>{_fmt(pose)}</pose>
        <geometry>{geometry}</geometry>
{material}      </{kind}>
"""


def _geometry(name: str, pose, geometry: str, color: str) -> str:
    return _shape("collision", name, pose, geometry, color) + _shape(
        "visual", name + "_visual", pose, geometry, color
    )


def _box(center, size, rpy=(0, 0, 0)) -> tuple:
    return tuple(center) + tuple(rpy), f"<box><size>{_fmt(size)}</size></box>"


def _link(name: str, parent: str, pose, inertial: str, geometry: str) -> str:
    return f"""    <link name="{name}">
      <pose relative_to="{parent}">{_fmt(pose)}</pose>
{inertial}{geometry}    </link>
"""


def _joint(name: str, parent: str, child: str, limits, mimic: str | None = None) -> str:
    lower, upper, effort = limits
    mimic_xml = (
        f'\n      <drake:mimic joint="{mimic}" multiplier="1" offset="0"/>' if mimic else ""
    )
    return f"""    <joint name="{name}" type="revolute">
      <parent>{parent}</parent>
      <child>{child}</child>
      <axis>
        <xyz>0 0 1</xyz>
        <limit><lower>{lower}</lower><upper>{upper}</upper><effort>{effort}</effort><velocity>{VELOCITY_LIMIT}</velocity></limit>
        <dynamics><damping>0.01</damping></dynamics>
      </axis>{mimic_xml}
    </joint>
"""


def finger(name: str) -> str:
    xyz, rpy = FINGER_BASES[name]
    skin = "0.85 0.85 0.85 1"
    tip_color = "0.9 0.6 0.3 1"
    knuckle_pose, knuckle_geo = _box(*KNUCKLE_BOX)
    r_prox, l_prox, prox_centers = PROXIMAL_CAPSULES
    proximal_geo = f"<capsule><radius>{r_prox}</radius><length>{l_prox:.15g}</length></capsule>"
    r_med, l_med = MEDIAL_CAPSULE
    medial_geo = f"<capsule><radius>{r_med}</radius><length>{l_med}</length></capsule>"
    distal_geo = (
        f"<capsule><radius>{FINGERTIP_RADIUS}</radius>"
        f"<length>{FINGERTIP_CENTER[1]}</length></capsule>"
    )
    tip_geo = f"<sphere><radius>{FINGERTIP_RADIUS}</radius></sphere>"
    out = [f"    <!-- {name}: J0 abduction, J1 MCP, J2 PIP, J3 DIP (J3 = J2) -->\n"]
    out.append(_link(f"{name}_knuckle", "palm", xyz + rpy, _inertial(*KNUCKLE_INERTIAL),
                     _geometry(f"{name}_knuckle", knuckle_pose, knuckle_geo, skin)))
    out.append(_joint(f"{name}_j0", "palm", f"{name}_knuckle", JOINT_LIMITS["j0"]))
    proximal = "".join(_geometry(f"{name}_proximal" + ("" if k == 0 else f"_{k}"), center + (0, HALF_PI, 0),
                                 proximal_geo, skin)
                       for k, center in enumerate(prox_centers))
    out.append(_link(f"{name}_proximal", f"{name}_knuckle", (0, 0, 0, HALF_PI, 0, 0),
                     _inertial(*PROXIMAL_INERTIAL), proximal))
    out.append(_joint(f"{name}_j1", f"{name}_knuckle", f"{name}_proximal", JOINT_LIMITS["j1"]))
    out.append(_link(f"{name}_medial", f"{name}_proximal", (0.055, 0, 0, 0, 0, 0),
                     _inertial(*MEDIAL_INERTIAL),
                     _geometry(f"{name}_medial", (l_med / 2, 0, 0, 0, HALF_PI, 0),
                               medial_geo, skin)))
    out.append(_joint(f"{name}_j2", f"{name}_proximal", f"{name}_medial", JOINT_LIMITS["j2"]))
    out.append(_link(f"{name}_distal", f"{name}_medial", (0.025, 0, 0, 0, 0, -HALF_PI),
                     _inertial(*DISTAL_INERTIAL),
                     _geometry(f"{name}_distal", (0, FINGERTIP_CENTER[1] / 2, 0, HALF_PI, 0, 0),
                               distal_geo, skin)
                     + _shape("visual", f"{name}_fingertip", FINGERTIP_CENTER + (0, 0, 0),
                              tip_geo, tip_color)))
    out.append(_joint(f"{name}_j3", f"{name}_medial", f"{name}_distal", JOINT_LIMITS["j3"],
                      mimic=f"{name}_j2"))
    out.append(f"""    <frame name="{name}_tip" attached_to="{name}_distal">
      <pose relative_to="{name}_distal">0 0.025 0 {HALF_PI:.15g} 0 {math.pi:.15g}</pose>
    </frame>
    <frame name="{name}_fingertip_center" attached_to="{name}_distal">
      <pose relative_to="{name}_distal">{_fmt(FINGERTIP_CENTER)} 0 0 0</pose>
    </frame>
""")
    return "".join(out)


def hand_sdf() -> str:
    palm_pose, palm_geo = _box(*PALM_BOX)
    thenar_pose, thenar_geo = _box(*THENAR_BOX)
    palm_inertia = _box_inertia(PALM_MASS, PALM_BOX[1]) + (0.0, 0.0, 0.0)
    palm = _link("palm", "__model__", (0, 0, 0, 0, 0, 0),
                 _inertial(PALM_MASS, PALM_BOX[0], palm_inertia),
                 _geometry("palm", palm_pose, palm_geo, "0.3 0.3 0.35 1")
                 + _geometry("thenar", thenar_pose, thenar_geo, "0.3 0.3 0.35 1"))
    fingers = "".join(finger(name) for name in FINGER_BASES)
    # The palm box is a coarse hull whose top edge carries the finger bases: each
    # proximal link (the thumb's at the thenar) touches it when flexed, so palm ↔
    # proximal is filtered like the adjacent pairs (spec §6).
    filters = "".join(
        f"""    <drake:collision_filter_group name="{name}_base">
      <drake:member>palm</drake:member>
      <drake:member>{name}_proximal</drake:member>
      <drake:ignored_collision_filter_group>{name}_base</drake:ignored_collision_filter_group>
    </drake:collision_filter_group>
"""
        for name in FINGER_BASES
    )
    return f"""<?xml version="1.0"?>
<!--
  DLR/HIT Hand II (five identical 3-DoF fingers, 15 independent DoF), right hand.
  Generated by models/sdf/generate_hand.py; do not edit by hand.
  Source of every number: shared/specs/dlr_hit_hand_ii.md (kinematics §1-3 from S1,
  masses and inertias §4, efforts §5, primitive geometry §6).

  Frames:
    hand             the spec's HandBaseTF: +z along the fingers, +x palm normal
                     (palmar side), +y toward the thumb. It coincides with `palm`.
    <finger>_tip     the spec's DH tool frame (z along the finger, x palmar),
                     25 mm along the distal link's y axis.
    <finger>_fingertip_center
                     centre of the spherical fingertip surface: radius
                     {FINGERTIP_RADIUS} m, centred at {_fmt(FINGERTIP_CENTER)} m in the
                     distal link frame (y along the finger, x dorsal). It is the
                     end cap of the distal collision capsule.
  J3 (DIP) is coupled 1:1 to J2 (PIP) with drake:mimic, which needs a discrete plant
  to simulate. Adjacent links are not checked for collision (Drake filters bodies
  joined by a joint); palm and each proximal link overlap at the palm's top edge
  (the thumb's at the thenar) and are filtered too.
-->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="dlr_hit_hand_ii">
{palm}    <frame name="hand" attached_to="palm">
      <pose relative_to="palm">0 0 0 0 0 0</pose>
    </frame>
{fingers}{filters}
  </model>
</sdf>
"""


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("dlr_hit_hand_ii.sdf")
    out.write_text(hand_sdf())
    print(f"wrote {out}")
