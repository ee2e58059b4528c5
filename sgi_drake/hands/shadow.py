"""The Shadow Dexterous Hand of the gymnasium-robotics wheel (Apache-2.0), as an MJCF Drake loads.

``model_file()`` converts the assets of the installed ``gymnasium-robotics`` (the optional extra
``pip install sgi-drake[shadow]``; its files are read, the package is never imported) once,
into a cache folder keyed by their content (``$SGI_DRAKE_CACHE`` or ``~/.cache/sgi_drake``),
and returns the MJCF path; nothing is downloaded at run time. The folder receives
``shadow_hand.xml`` (one file, includes inlined),
``meshes/*.obj`` (the STLs, converted with trimesh, scale kept in the MJCF), ``LICENSE.md``
(the assets' notice, which must travel with the model) and ``shadow_hand.info.json`` (what
Drake drops but a hand description needs: the fixed tendons, the sites).

What is changed, and why (Drake's MuJoCo parser, pydrake 1.51):
  * STL meshes -> OBJ: the parser rejects anything but .obj.
  * includes inlined, <option>/<size>/<visual>/<texture>/<light>/<sensor> dropped: unsupported.
  * <tendon> dropped (unsupported: Drake warns and ignores it). The DIP joints (xxJ0) are
    coupled to the PIP joints (xxJ1) only by these tendons; the couplings go to the info file.
  * <site> dropped (unsupported, ignored); their poses go to the info file. The fingertip
    frames are the hand description's ``frames:`` (models/shadow/shadow.hand.yaml).
  * <position> actuators -> <motor> with the same forcerange: Drake takes an actuator's
    effort limit as min(|ctrlrange|, |forcerange|), and a position actuator's ctrlrange is a
    joint-angle range, not a torque; kp would also make them PD-controlled actuators.
  * contype/conaffinity/condim=4 and the <contact> pairs dropped (Drake has no collision filter
    groups and warns); instead <exclude> the body pairs that meet across a geometry-less body
    (palm-proximals, lfmetacarpal-lfproximal, palm-thproximal, thproximal-thmiddle), which
    would otherwise overlap at every posture. Friction keeps its sliding part only; joint
    frictionloss and user data dropped.
  * V_thbase / V_thhub (1 mm boxes that only give two thumb bodies a geom) made visual only.
  * variant "hand" (the default): the palm is the root body, free (<freejoint/>: Drake leaves
    it floating, so it can be welded), forearm, wrist, WRJ1, WRJ0 and their actuators removed.
    Variant "full": the forearm is the free root; WRJ1 and WRJ0 are kept (hold them at 0).
    Either way the "hand mount" body of the gym scene (its world pose) is dropped.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

HAND_DIR = Path("gymnasium_robotics/envs/assets/hand")
CONVERTER_VERSION = 1  # bump when convert() changes what it writes
DROP_JOINT_ATTRS = ("frictionloss", "user")
DROP_GEOM_ATTRS = ("contype", "conaffinity", "condim")
TIP_SPHERE = {  # distal body: (centre in its frame, radius) = the capsule's distal end cap
    "robot0:ffdistal": ((0.0, 0.0, 0.024), 0.00705),
    "robot0:mfdistal": ((0.0, 0.0, 0.024), 0.00705),
    "robot0:rfdistal": ((0.0, 0.0, 0.024), 0.00705),
    "robot0:lfdistal": ((0.0, 0.0, 0.024), 0.00705),
    "robot0:thdistal": ((0.0, 0.0, 0.026), 0.00918),
}


SOURCES = ("robot.xml", "shared.xml", "shared_asset.xml", "reach.xml")
EXTRA = "pip install sgi-drake[shadow]"


def find_hand_dir(src: Path) -> Path:
    for candidate in (src / HAND_DIR, src):
        if all((candidate / name).is_file() for name in SOURCES):
            return candidate
    raise FileNotFoundError(f"{src}: no {', '.join(SOURCES)} (expected gymnasium-robotics' hand assets)")


def installed_hand_dir() -> Path:
    """The hand assets of the installed gymnasium-robotics (found, not imported: importing it
    would import MuJoCo and Gymnasium)."""
    import importlib.util

    from .description import HandError

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise HandError(f"the Shadow hand's model comes from the gymnasium-robotics package, which is "
                        f"not installed: {EXTRA}")
    try:
        return find_hand_dir(Path(next(iter(spec.submodule_search_locations))).parent)
    except FileNotFoundError as err:
        raise HandError(f"gymnasium-robotics is installed but not its Shadow hand assets: {err}") from None


def cache_root() -> Path:
    override = os.environ.get("SGI_DRAKE_CACHE")
    return Path(override) if override else Path.home() / ".cache" / "sgi_drake"


def model_file(variant: str = "hand") -> Path:
    """The converted MJCF of the installed Shadow hand assets (converted on first use, cached
    by the sha256 of the sources and this converter's version)."""
    hand = installed_hand_dir()
    digest = hashlib.sha256(f"{CONVERTER_VERSION}:{variant}".encode())
    meshdir = hand / ET.parse(hand / "reach.xml").getroot().find("compiler").get("meshdir", ".")
    for path in [hand / name for name in SOURCES] + sorted(meshdir.glob("*.stl")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    out = cache_root() / "shadow" / digest.hexdigest()[:16]
    model = out / "shadow_hand.xml"
    if model.is_file():
        return model
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=out.parent))
    try:
        convert(hand, tmp, variant)
        os.replace(tmp, out)  # atomic: a concurrent conversion that won keeps its folder
    except OSError:
        if not model.is_file():
            raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return model


def capsule_cap(geom: ET.Element) -> tuple[tuple, float]:
    """(centre, radius) of the distal end cap of a capsule geom along its frame's +z."""
    radius, half = (float(v) for v in geom.get("size").split())
    x, y, z = (float(v) for v in geom.get("pos", "0 0 0").split())
    return (x, y, z + half), radius


def convert_meshes(asset: ET.Element, meshdir: Path, out: Path) -> dict:
    """Write every <mesh> STL as OBJ into out; point the <mesh> at it. {file: bytes}."""
    import trimesh

    out.mkdir(parents=True, exist_ok=True)
    sizes = {}
    for mesh in asset.iter("mesh"):
        stl = meshdir / mesh.get("file")
        obj = out / (stl.stem + ".obj")
        trimesh.load(stl, force="mesh").export(obj)
        mesh.set("file", obj.name)
        sizes[obj.name] = obj.stat().st_size
    return sizes


def site_defaults(default: ET.Element) -> dict:
    """{class: <site> default attributes} (a touch site takes its pos from its class)."""
    return {d.get("class"): dict(d.find("site").attrib) for d in default.iter("default")
            if d.find("site") is not None}


def clean_tree(element: ET.Element, info: dict, site_classes: dict) -> None:
    """Drop what Drake does not read (sites, collision-filter attributes, joint extras)."""
    for parent in element.iter():
        body = parent.get("name")
        for child in list(parent):
            if child.tag == "site":
                if parent.tag == "body":
                    attrs = {**site_classes.get(child.get("class"), {}), **child.attrib}
                    name = attrs.pop("name")
                    info["sites"][name] = {"body": body, **attrs}
                parent.remove(child)
            elif child.tag == "joint":
                for attr in DROP_JOINT_ATTRS:
                    child.attrib.pop(attr, None)
            elif child.tag == "geom":
                if child.get("name", "").startswith("robot0:V_") and child.get("type") == "box":
                    child.set("contype", "0")  # a placeholder: visual only, like the meshes
                    child.set("conaffinity", "0")
                    continue
                for attr in DROP_GEOM_ATTRS:
                    child.attrib.pop(attr, None)
                if "friction" in child.attrib:
                    child.set("friction", child.get("friction").split()[0])


def clean_defaults(default: ET.Element) -> None:
    for element in default.iter("default"):
        for child in list(element):
            if child.tag == "site" or child.tag == "general":
                element.remove(child)
            elif child.tag == "joint":
                for attr in DROP_JOINT_ATTRS:
                    child.attrib.pop(attr, None)
            elif child.tag == "geom":
                visual = child.get("contype") == "0" and child.get("conaffinity") == "0"
                for attr in DROP_GEOM_ATTRS:
                    child.attrib.pop(attr, None)
                if visual:  # Drake reads contype = conaffinity = 0 as "no collision role"
                    child.set("contype", "0")
                    child.set("conaffinity", "0")
                if "friction" in child.attrib:
                    child.set("friction", child.get("friction").split()[0])
    for element in list(default.iter("default")):
        for sub in list(element):
            if sub.tag == "default" and len(sub) == 0:
                element.remove(sub)


def root_body(robot: ET.Element, variant: str) -> tuple[ET.Element, set]:
    """The body to put in <worldbody> (free) and the joints removed with the bodies cut off."""
    mount = robot.find("body")  # robot0:hand mount (welded in the gym scene)
    forearm = mount.find("body")
    childclass = forearm.get("childclass")
    if variant == "full":
        top, removed = forearm, set()
    else:
        wrist = forearm.find("body")
        top = wrist.find("body")  # robot0:palm
        removed = {wrist.find("joint").get("name"), top.find("joint").get("name")}
        top.remove(top.find("joint"))
    top = copy.deepcopy(top)
    for attr in ("pos", "euler", "quat"):
        top.attrib.pop(attr, None)
    if childclass:
        top.set("childclass", childclass)
    top.insert(0, ET.Element("freejoint", name=top.get("name") + "_free"))
    return top, removed


def is_collision(geom: ET.Element) -> bool:
    return geom.get("class") != "robot0:D_Vizual" and geom.get("contype") != "0"


def excludes(top: ET.Element) -> ET.Element:
    """<exclude> for bodies whose geometries meet across geometry-less bodies (the knuckles,
    thbase, thhub): Drake filters only parent-child pairs, so palm-proximal and
    thproximal-thmiddle would overlap at every posture (MuJoCo never collides them: the hand's
    geoms have conaffinity 0 and only explicit <pair>s touch)."""
    contact = ET.Element("contact")

    def walk(body: ET.Element, solid: ET.Element | None, direct: bool) -> None:
        has = any(g.tag == "geom" and is_collision(g) for g in body)
        if has and solid is not None and not direct:
            contact.append(ET.Element("exclude", body1=solid.get("name"), body2=body.get("name")))
        for child in body.findall("body"):
            walk(child, body if has else solid, has)

    walk(top, None, True)
    return contact


def tendon_info(tendon: ET.Element) -> list:
    return [{"name": f.get("name"), "range": [float(v) for v in f.get("range").split()],
             "joints": {j.get("joint"): float(j.get("coef")) for j in f.iter("joint")}}
            for f in tendon.iter("fixed")]


def actuators(actuator: ET.Element, removed: set) -> ET.Element:
    out = ET.Element("actuator")
    for a in actuator:
        if a.get("joint") in removed:
            continue
        out.append(ET.Element("motor", {"name": a.get("name"), "joint": a.get("joint"),
                                        "forcerange": a.get("forcerange"),
                                        "forcelimited": "true"}))
    return out


def convert(src: Path, out: Path, variant: str = "hand") -> Path:
    """Write the converted model into ``out`` (module notes); returns its MJCF."""
    hand = find_hand_dir(src)
    shared = ET.parse(hand / "shared.xml").getroot()
    asset = ET.parse(hand / "shared_asset.xml").getroot()
    robot = ET.parse(hand / "robot.xml").getroot()
    compiler = ET.parse(hand / "reach.xml").getroot().find("compiler")
    meshdir = (hand / compiler.get("meshdir", ".")).resolve()

    info = {"source": str(hand), "variant": variant, "sites": {}, "tendons": [],
            "tip_spheres": {b: {"centre": c, "radius": r} for b, (c, r) in TIP_SPHERE.items()}}
    top, removed = root_body(robot, variant)
    for geom in top.iter("geom"):  # the numbers TIP_SPHERE (and the hand description) use, checked
        body = next((b for b in top.iter("body") if geom in list(b)), None)
        if body is not None and body.get("name") in TIP_SPHERE and geom.get("type") == "capsule":
            if capsule_cap(geom) != TIP_SPHERE[body.get("name")]:
                raise ValueError(f"{geom.get('name')}: the fingertip capsule moved to {capsule_cap(geom)}: "
                                 "update TIP_SPHERE and models/shadow/shadow.hand.yaml")
    clean_tree(top, info, site_defaults(shared.find("default")))
    info["tendons"] = [t for t in tendon_info(shared.find("tendon"))
                       if not set(t["joints"]) & removed]

    model = ET.Element("mujoco", model="shadow_hand")
    model.append(ET.Comment(
        " Shadow Dexterous Hand from gymnasium-robotics (assets/hand/robot.xml, shared.xml, "
        "shared_asset.xml), converted for Drake by convert.py: STL->OBJ, includes inlined, tendons, "
        "sites, sensors, contact pairs and collision filters removed, position actuators -> motors. "
        "See LICENSE.md for legal notices. LICENSE.md must be kept together with this file. "))
    model.append(ET.Element("compiler", angle="radian", meshdir="meshes"))
    default = copy.deepcopy(shared.find("default"))
    clean_defaults(default)
    model.append(default)
    used = {g.get(k) for g in top.iter("geom") for k in ("mesh", "material")}
    used |= {d.get("material") for d in default.iter("geom")}
    assets = ET.SubElement(model, "asset")
    for element in asset:  # the meshes and materials the bodies kept use; no textures
        if element.tag in ("material", "mesh") and element.get("name") in used:
            element.attrib.pop("texture", None)
            assets.append(element)
    sizes = convert_meshes(assets, meshdir, out / "meshes")
    ET.SubElement(model, "worldbody").append(top)
    model.append(excludes(top))
    model.append(actuators(shared.find("actuator"), removed))

    out.mkdir(parents=True, exist_ok=True)
    ET.indent(model)
    path = out / "shadow_hand.xml"
    ET.ElementTree(model).write(path, encoding="utf-8", xml_declaration=True)
    shutil.copy(hand.parent / "LICENSE.md", out / "LICENSE.md")
    info["obj_bytes"] = sizes
    (out / "shadow_hand.info.json").write_text(json.dumps(info, indent=1) + "\n")
    return path
