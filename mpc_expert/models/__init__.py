"""The paper's five sub-models (Section 2), written on casadi symbols.

Each function works on ``casadi.SX`` (to build the MPC's derivatives) and on numbers (casadi
evaluates them as ``DM``). Numbers come from :func:`mpc_expert.params.vehicle_params`.

* :mod:`.rigid_body`     single rigid-body dynamics, Eqs. (1)-(2), with the composite inertia I(q)
* :mod:`.kinematics`     full kinematics of the wheel centres, Eqs. (4)-(5)
* :mod:`.wheel_dynamics` wheel rotational dynamics, Eq. (6)
* :mod:`.tire`           tire forces from slip, Eq. (7)
* :mod:`.skid_steer`     skid-steer kinematics, Eq. (8), and its inverse used for references, Eq. (22)
"""
