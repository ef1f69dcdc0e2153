"""MJCF for the rope scene: a chain of capsules joined by ball joints on a table.

The paper's scene (section V-A): 70 capsules 10 mm long and 10 mm thick, ball joints with
bending stiffness 0.005 and damping 0.05, capsule friction 0.8, ground friction 1.0.

Body tree: the middle capsule carries the free joint and the chain hangs off it in two branches
(towards segment 0 and towards segment L-1), which halves the tree's depth and with it the cost
of a step against rooting the tree at one end. Every capsule body has its frame at the capsule
centre with the capsule along the body's local +x axis, which points from segment i towards
segment i+1 in both branches.

Contacts: MuJoCo filters parent/child pairs (i, i+1); pairs (i, i+2) are excluded as well since
at rest their end caps touch and produce false contacts that resist bending.

Joints: ``ball`` (the paper's) joins the capsules by 3-dof ball joints: bend in two directions and
twist. ``universal``, not the paper's scene, joins them by two hinges each (about the parent's z
axis, then the new y axis): bend without twist, 2/3 of the degrees of freedom per branch.
``bench-sim --compare`` measures both against the ball rope's converged reference
(docs/simulation.md).

Table contact: the lowest point of a capsule over a plane is always one of its two end-cap centres,
so capsule/plane contact is exactly sphere/plane contact at the joint points. Two capsules share
each joint point, and letting both collide with the table duplicates every floor contact (two per
point). The capsules therefore collide only with each other, and one massless sphere of the rope's
radius at every joint point (L + 1 of them) collides only with the table: the same contact set
with half the constraint rows.

Stability: a 1.3 g capsule has a rotational inertia of ~2e-8 kg m^2, too little for the grasp weld
at dt = 5 ms; ``joint_armature`` (1e-7 kg m^2 per joint dof) keeps the integrator stable. The
joints are damping dominated (armature / damping = 2 us, bending relaxation b / k = 10 s), so
the armature does not change where the rope settles (docs/simulation.md, the scene's choices).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

from ropedreamer_core.settings import check_settings, setting

MIN_SEGMENTS = 3
JOINTS = ("ball", "universal")
UNIVERSAL_AXES = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0))
"""Hinge axes of a universal joint, in the order MuJoCo applies them (in the child's frame)."""
_SELF_BIT = 2  # capsule/capsule contacts
_TABLE_BIT = 4  # joint-point sphere/table contacts


@dataclasses.dataclass(frozen=True)
class RopeSceneConfig:
    """Physical and numerical parameters of the rope scene.

    ``joints``: ``ball`` (the paper's) or ``universal`` (no twist; see the module docstring).
    Lengths in metres, time in seconds, stiffness in N*m/rad, damping in N*m*s/rad.
    Density (kg/m^3) is not given by the paper; 1000 gives 1.3 g per segment. The grasp weld is a
    spring-damper with time constant ``grasp_timeconst_s`` (critically damped); ``joint_armature``
    [kg m^2] is numerical rotor inertia (see the module docstring).
    """

    n_segments: int = setting(70, "rope segments L", low=MIN_SEGMENTS, flag="segments")
    link_length_m: float = 0.010
    radius_m: float = 0.005
    density_kg_m3: float = 1000.0
    joint_stiffness: float = 0.005
    joint_damping: float = 0.05
    joint_armature: float = 1e-7
    joints: str = setting(
        "ball",
        "ball: the paper's scene; universal: no twist, cheaper per step, not the paper's scene "
        "(docs/simulation.md: speed and fidelity)",
        choices=JOINTS,
    )
    capsule_friction: float = 0.8
    floor_friction: float = 1.0
    grasp_timeconst_s: float = 0.01
    # numerics
    timestep_s: float = 0.005
    solver: str = "CG"
    iterations: int = 10
    tolerance: float = 1e-5
    jacobian: str = "sparse"
    integrator: str = "implicitfast"

    def __post_init__(self) -> None:
        check_settings(self)
        for name in ("link_length_m", "radius_m", "density_kg_m3", "timestep_s", "capsule_friction", "floor_friction"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("joint_stiffness", "joint_damping", "joint_armature", "tolerance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be at least 1, got {self.iterations}")
        if self.grasp_timeconst_s < 2 * self.timestep_s:
            raise ValueError(
                f"grasp_timeconst_s ({self.grasp_timeconst_s} s) must be at least 2 timesteps ({2 * self.timestep_s} s)"
            )
        if self.solver not in ("CG", "Newton", "PGS"):
            raise ValueError(f"unknown solver {self.solver!r}")

    def to_dict(self) -> dict:
        """The fields as a dict, ``joints`` only when it is not the paper's ``ball``: dataset
        manifests written before the field existed keep their hashes, and resume."""
        fields = dataclasses.asdict(self)
        if fields["joints"] == "ball":
            del fields["joints"]
        return fields

    def converged_reference(self) -> "RopeSceneConfig":
        """The same scene integrated tightly: dt 1 ms, Newton, dense, tolerance 1e-10."""
        return dataclasses.replace(
            self, timestep_s=0.001, solver="Newton", iterations=200, tolerance=1e-10, jacobian="dense"
        )

    @property
    def root_segment(self) -> int:
        """Index of the capsule that carries the free joint (the middle one)."""
        return self.n_segments // 2


def body_name(segment: int) -> str:
    return f"seg{segment}"


def weld_name(segment: int) -> str:
    return f"grasp{segment}"


GRIPPER_BODY = "gripper"


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def build_scene_xml(config: RopeSceneConfig) -> str:
    """MJCF text of the scene: floor, rope lying straight along +x centred at the origin,
    a mocap gripper body and one (inactive) weld per segment that attaches it to the gripper.

    Each weld's anchor is the segment's recorded point (its capsule's start), so the gripper
    carries exactly that point; its solref time constant is ``grasp_timeconst_s`` (a physical
    parameter, so that the converged reference simulates the same grasp).
    """
    n, half = config.n_segments, config.link_length_m / 2
    root = ET.Element("mujoco", model=f"rope{n}")
    ET.SubElement(
        root,
        "option",
        timestep=_fmt(config.timestep_s),
        solver=config.solver,
        iterations=str(config.iterations),
        tolerance=_fmt(config.tolerance),
        jacobian=config.jacobian,
        cone="pyramidal",
        integrator=config.integrator,
    )
    ET.SubElement(root, "size", memory="16M")
    default = ET.SubElement(root, "default")
    ET.SubElement(
        default,
        "geom",
        type="capsule",
        size=_fmt(config.radius_m),
        density=_fmt(config.density_kg_m3),
        friction=_fmt(config.capsule_friction, 0.005, 0.0001),
        condim="3",
        contype=str(_SELF_BIT),
        conaffinity=str(_SELF_BIT),
    )
    ET.SubElement(
        default,
        "joint",
        type="ball",
        stiffness=_fmt(config.joint_stiffness),
        damping=_fmt(config.joint_damping),
        armature=_fmt(config.joint_armature),
    )
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(
        world,
        "geom",
        name="floor",
        type="plane",
        size="2 2 0.1",
        friction=_fmt(config.floor_friction, 0.005, 0.0001),
        contype="0",
        conaffinity=str(_TABLE_BIT),
    )
    ET.SubElement(world, "body", name=GRIPPER_BODY, mocap="true", pos=_fmt(0, 0, -1))

    r = config.root_segment
    x0 = -(n * config.link_length_m) / 2  # start point of segment 0
    root_body = ET.SubElement(
        world, "body", name=body_name(r), pos=_fmt(x0 + (r + 0.5) * config.link_length_m, 0, config.radius_m)
    )
    ET.SubElement(root_body, "freejoint", name="root")
    _add_capsule(root_body, half, config.radius_m, start_sphere=True, end_sphere=r == n - 1)
    # branch towards segment n-1: child i sits one link further along +x, jointed at its start
    parent = root_body
    for i in range(r + 1, n):
        parent = ET.SubElement(parent, "body", name=body_name(i), pos=_fmt(config.link_length_m, 0, 0))
        _add_joint(parent, config.joints, f"j{i}", -half)
        _add_capsule(parent, half, config.radius_m, start_sphere=True, end_sphere=i == n - 1)
    # branch towards segment 0: child i sits one link back along -x, jointed at its end
    parent = root_body
    for i in range(r - 1, -1, -1):
        parent = ET.SubElement(parent, "body", name=body_name(i), pos=_fmt(-config.link_length_m, 0, 0))
        _add_joint(parent, config.joints, f"j{i}", half)
        _add_capsule(parent, half, config.radius_m, start_sphere=True, end_sphere=False)

    contact = ET.SubElement(root, "contact")
    for i in range(n - 2):
        ET.SubElement(contact, "exclude", body1=body_name(i), body2=body_name(i + 2))
    equality = ET.SubElement(root, "equality")
    for i in range(n):
        ET.SubElement(
            equality,
            "weld",
            name=weld_name(i),
            body1=GRIPPER_BODY,
            body2=body_name(i),
            active="false",
            anchor=_fmt(-half, 0, 0),
            relpose="0 0 0 1 0 0 0",
            solref=_fmt(config.grasp_timeconst_s, 1.0),
        )
    return ET.tostring(root, encoding="unicode")


def _add_joint(body: ET.Element, joints: str, name: str, x_m: float) -> None:
    """The joint(s) of ``body`` to its parent at local ``(x_m, 0, 0)``: a ball, or two hinges."""
    if joints == "ball":
        ET.SubElement(body, "joint", name=name, pos=_fmt(x_m, 0, 0))
        return
    for axis_name, axis in zip("zy", UNIVERSAL_AXES):
        ET.SubElement(body, "joint", name=f"{name}{axis_name}", type="hinge", axis=_fmt(*axis), pos=_fmt(x_m, 0, 0))


def _add_capsule(body: ET.Element, half_length_m: float, radius_m: float, start_sphere: bool, end_sphere: bool) -> None:
    """Capsule along local x plus the massless table-contact spheres at its start / end point."""
    ET.SubElement(body, "geom", fromto=_fmt(-half_length_m, 0, 0, half_length_m, 0, 0))
    for wanted, x in ((start_sphere, -half_length_m), (end_sphere, half_length_m)):
        if wanted:
            ET.SubElement(
                body,
                "geom",
                type="sphere",
                pos=_fmt(x, 0, 0),
                size=_fmt(radius_m),
                density="0",
                contype=str(_TABLE_BIT),
                conaffinity="0",
                group="3",
            )
