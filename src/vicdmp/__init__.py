"""vicdmp: learn variable-impedance skills from demonstrations and run them on a simulated Panda.

Notation shared by every module (METHOD.md):

==========  ===============================================================
symbol      meaning
==========  ===============================================================
p           end-effector position in the robot base frame, m, shape (3,)
q           end-effector orientation, unit quaternion (w, x, y, z), shape (4,)
u           tangent vector ``log(q * q̄_ref)`` (half rotation vector), rad
k           stiffness, 6 values: translation N/m (x, y, z), rotation N·m/rad
g           DMP goal (g_p position, q_g orientation, k_g stiffness)
τ (tau)     DMP temporal scaling, s (the duration of the movement)
x           DMP canonical phase, 1 -> exp(-α_x)
f(x)        DMP forcing term
K, D        Cartesian stiffness and damping matrices, 6×6
T           common duration of the aligned demonstrations, s
H           number of Gaussian components of a mixture
==========  ===============================================================
"""

__version__ = "0.1.0"
