"""Names, indices and sign conventions shared by every module.

Conventions (SI units and radians everywhere):

* World frame: MuJoCo, z up, +x is the walking direction, gravity (0, 0, -9.81).
* Joint angles q are MuJoCo hinge angles: + is hip flexion, hip abduction, knee
  flexion and ankle dorsiflexion (axis signs in the MJCF fix this for both legs).
  The GH2010 "interior" angle convention (phi, + = extension) is reached only
  through :func:`reflex_mjx.joints.to_paper_angles`.
* Muscle tension is >= 0. Joint torques from muscles are converted to MuJoCo
  generalized forces in one place (:func:`reflex_mjx.muscle.joint_torques`).
* Contact penetration depth is >= 0 when penetrating; normal force >= 0.
* Costs: lower is better.

Per-muscle arrays have shape (2, 9): leg-major in SIDES order, muscles in
MUSCLES order. Per-leg joint arrays have shape (2, 4) in LEG_JOINTS order.
"""

SIDES = ("l", "r")
SIDE_NAMES = ("left", "right")
# lateral direction of each leg in the world frame (+y is left)
SIDE_SIGN = (1.0, -1.0)

MUSCLES = ("SOL", "TA", "GAS", "VAS", "HAM", "GLU", "HFL", "HAB", "HAD")
N_MUSCLES_PER_LEG = len(MUSCLES)
N_MUSCLES = 2 * N_MUSCLES_PER_LEG
MUSCLE_INDEX = {name: i for i, name in enumerate(MUSCLES)}

# Order of the per-leg hinge joints in the MJCF chain: pelvis -> hip ab/adduction
# -> hip flexion -> knee -> ankle.
LEG_JOINTS = ("hip_abd", "hip_flex", "knee", "ankle")
N_LEG_JOINTS = len(LEG_JOINTS)
HIP_ABD, HIP_FLEX, KNEE, ANKLE = range(4)
JOINT_NAMES = tuple(f"{j}_{s}" for s in SIDES for j in LEG_JOINTS)

# qpos / qvel layout: free joint (7 / 6) then the 8 hinges in JOINT_NAMES order.
QPOS_HINGE0 = 7
QVEL_HINGE0 = 6
NQ = 15
NV = 14

BODIES = ("trunk",) + tuple(
    f"{b}_{s}" for s in SIDES for b in ("thigh", "shank", "foot")
)

# Contacts: per foot a heel and a ball lumped contact (the normal force is
# computed at the lumped centre), each carrying two virtual points spread
# laterally (friction state per virtual point).
CONTACTS = ("heel", "ball")
N_CONTACTS_PER_FOOT = 2
N_VIRTUAL_PER_CONTACT = 2
N_VIRTUAL = 2 * N_CONTACTS_PER_FOOT * N_VIRTUAL_PER_CONTACT  # 8

GRAVITY = 9.81
