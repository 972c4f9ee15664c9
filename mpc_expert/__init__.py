"""The paper's switched-system MPC + whole-body controller as an expert policy (to come).

Issues 3-5 fill this package: the five sub-models, the MPC, the WBC and ``MPCExpert``.
"""
