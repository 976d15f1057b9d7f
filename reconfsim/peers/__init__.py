"""reconfsim beside the simulators a user would otherwise take for this arm (``bench --peers``):
MuJoCo (a weld equality, soft constraints), Drake (a weld constraint in its SAP discrete solver)
and Pinocchio's own ``constraintDynamics`` (its proximal solver, Baumgarte-stabilized) under
scipy's DOP853 and a classical RK4, each built from the URDF reconfsim expands and fed the same
initial state and the same torque function.

Modules: :mod:`.problem` (the shared model, state, torque and measures), one module per peer
(:mod:`.mujoco_peer`, :mod:`.drake_peer`, :mod:`.pinocchio_peer`, :mod:`.reconfsim_peer`), and
:mod:`.compare` (the cases, the step sizes, the table and the figure).
"""
