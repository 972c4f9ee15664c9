"""The notes of scripts/reproduce_paper.py follow the figures they are given (no simulation)."""

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("paper_notes", Path(__file__).parents[1] / "scripts" / "paper_notes.py")
notes = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(notes)

EXPERT = {"kind": "expert", "drive": "mpc", "wheel_contact": "slip", "balance": False, "anti_slip": True,
          "tire_model": "saturating", "R_joint_velocity": 1000.0, "env_id": "LegoWheel-Flat-v0",
          "control_mode": "torque", "control_freq": 500.0}
TROT = {**EXPERT, "wheel_contact": "rolling", "balance": True, "tire_model": "linear"}
CONTACT = {"kind": "contact_point", "wheel_speed": "reference", "env_id": "LegoWheel-Flat-v0", "control_mode": "torque",
           "control_freq": 500.0,
           "gains": {"kp_haa": 200.0, "kd_haa": 10.0, "kp_joint": 20.0, "kd_joint": 2.0, "kd_wheel": 3.0}}
VEHICLE = {"mass_kg": 15.2, "wheel_radius_m": 0.075, "torque_limit_Nm": 33.5, "wheel_damping": 0.0,
           "wheel_frictionloss": 0.0}
PAPER_T2 = {"RMS HFE torque (N·m)": 0.831, "max HFE torque (N·m)": 2.938, "RMS KFE torque (N·m)": 3.176,
            "max KFE torque (N·m)": 8.027, "RMS wheel torque (N·m)": 3.088, "max wheel torque (N·m)": 8.533}
PAPER_T3 = {"RMS HFE torque (N·m)": 7.542, "max HFE torque (N·m)": 16.846, "RMS KFE torque (N·m)": 2.354,
            "max KFE torque (N·m)": 7.946, "RMS wheel torque (N·m)": 2.506, "max wheel torque (N·m)": 8.269}


def scaled(paper: dict, factor: float) -> dict:
    return {k: v * factor for k, v in paper.items()}


def test_the_controller_is_described_from_its_settings():
    assert '`drive="mpc"`' in notes.controller_phrase(EXPERT)
    assert '`drive="wbc"`' in notes.controller_phrase({**EXPERT, "drive": "wbc"})
    rolling = notes.controller_phrase(TROT)
    assert "drive" not in rolling and "balance on the diagonal" in rolling
    assert "kd 3" in notes.controller_phrase(CONTACT) and "reference speeds" in notes.controller_phrase(CONTACT)


def test_comparison_with_the_paper_follows_the_figures():
    assert notes.paper_comparison(scaled(PAPER_T2, 0.5), PAPER_T2).startswith("All 6 of our torque figures are below")
    mixed = {**scaled(PAPER_T2, 0.5), "RMS KFE torque (N·m)": 4.0}
    text = notes.paper_comparison(mixed, PAPER_T2)
    assert text.startswith("Our torque figures are below the paper's except the RMS KFE torque (×0.5 to ×1.26")
    mostly_above = notes.paper_comparison({**scaled(PAPER_T2, 2.0), "RMS KFE torque (N·m)": 1.0}, PAPER_T2)
    assert mostly_above.startswith("Our torque figures are at or above the paper's except the RMS KFE torque")
    assert "at or above the paper's" in notes.paper_comparison(scaled(PAPER_T2, 2.0), PAPER_T2)


def test_the_reason_for_little_wheel_torque_follows_the_model():
    assert "no damping or friction loss" in notes.wheel_torque_sentence(0.01, 3.088, VEHICLE)
    lossy = notes.wheel_torque_sentence(0.01, 3.088, {**VEHICLE, "wheel_damping": 0.05})
    assert "damping (0.05 N·m·s/rad)" in lossy
    assert "as much as the hardware or more" in notes.wheel_torque_sentence(4.0, 3.088, VEHICLE)


def test_the_hip_carries_the_turn_only_when_it_does():
    carries = notes.hip_turn_sentence(5.3, 0.17, 7.542, 0.831)
    assert carries.startswith("As on the hardware, the hip carries the turn") and "×31.2" in carries
    assert notes.hip_turn_sentence(0.1, 0.17, 7.542, 0.831).startswith("Unlike on the hardware, the hip does not")


def test_knee_and_peaks_follow_the_figures():
    assert "higher than the paper's (3.84 against 2.35" in notes.knee_sentence(3.84, 2.354)
    assert "lower than the paper's" in notes.knee_sentence(1.0, 2.354)
    assert "matches the paper's within 10%" in notes.knee_sentence(2.4, 2.354)
    assert notes.peaks_sentence(scaled(PAPER_T3, 0.5), PAPER_T3).startswith("All 3 peaks are below")
    high = notes.peaks_sentence({**scaled(PAPER_T3, 0.5), "max KFE torque (N·m)": 9.0}, PAPER_T3)
    assert high == "At or above the paper's peaks: the max KFE torque."


def test_the_table_notes_are_built_from_two_different_runs():
    turn = {**scaled(PAPER_T3, 0.7), "mean yaw rate in the window (rad/s)": 2.502,
            "wheels' share of ∫Σ|τ·ω| dt (%)": 97.0}
    one = notes.spot_turn_note(turn, scaled(PAPER_T2, 0.2), PAPER_T3, PAPER_T2, VEHICLE, EXPERT, 0.6, 2.5, -43.22)
    other = notes.spot_turn_note({**turn, "RMS HFE torque (N·m)": 0.05, "wheels' share of ∫Σ|τ·ω| dt (%)": 20.0},
                                 scaled(PAPER_T2, 0.2), PAPER_T3, PAPER_T2, VEHICLE, {**EXPERT, "drive": "wbc"},
                                 0.6, 2.5, -43.22)
    assert "the hip carries the turn" in one and "does not carry" in other
    assert "dissipated in the tires' slide" in one and "the legs do the rest" in other
    assert '`drive="mpc"`' in one and '`drive="wbc"`' in other and "+0.08 %" in one
    straight = notes.straight_line_note(scaled(PAPER_T2, 0.3), PAPER_T2, VEHICLE, EXPERT, -52.33)
    assert "All 6 of our torque figures are below" in straight and "-52.33 %" in straight


def test_the_trot_ordering_and_ratios_follow_the_figures():
    paper_swing = {"roll variation (rad)": 0.0373, "pitch variation (rad)": 0.0405, "RMS HFE torque (N·m)": 1.1432,
                   "RMS KFE torque (N·m)": 6.5284}
    paper_stance = {"roll variation (rad)": 0.0136, "pitch variation (rad)": 0.0132, "RMS HFE torque (N·m)": 0.2731,
                    "RMS KFE torque (N·m)": 3.3907}
    trot = {"roll variation (rad)": 0.013, "pitch variation (rad)": 0.003, "RMS HFE torque (N·m)": 0.93,
            "RMS KFE torque (N·m)": 3.85}
    stance = {"roll variation (rad)": 4e-5, "pitch variation (rad)": 4e-5, "RMS HFE torque (N·m)": 0.21,
              "RMS KFE torque (N·m)": 2.0}
    controllers = {"trot": TROT, "same": TROT, "default": EXPERT}
    holds = notes.trot_note({"trot": trot, "same": stance, "default": stance}, paper_swing, paper_stance, VEHICLE,
                            controllers)
    assert "holds for all four figures" in holds and "×1.93, above that" in holds and "15.2 kg" in holds
    assert "no sensor noise" in holds  # our all-stance variation is below the paper's
    assert "support-line law" in holds  # TROT names no balance target
    on_plan = {"trot": {**TROT, "balance_target": "plan"}, "same": TROT, "default": EXPERT}
    planned = notes.trot_note({"trot": trot, "same": stance, "default": stance}, paper_swing, paper_stance, VEHICLE,
                              on_plan)
    assert "The MPC's plan balances the trot" in planned and "its lean and its landing wheels" in \
        notes.controller_phrase(on_plan["trot"])
    heavy = {**stance, "RMS KFE torque (N·m)": 4.0, "roll variation (rad)": 0.05}
    mixed = notes.trot_note({"trot": trot, "same": heavy, "default": stance}, paper_swing, paper_stance, VEHICLE,
                            controllers)
    assert "not for the roll variation (less in our trot" in mixed and "RMS KFE torque (less in our trot" in mixed
    assert "×0.963, below that" in mixed and "no sensor noise" not in mixed  # 0.05 rad: above the paper's 0.0136


def test_the_slope_note_states_the_roll_bound_either_way():
    inside = {0.5: {"seeds": 10, "crossed": 10, "max_abs_roll": 0.0047, "beyond": 0}}
    outside = {0.5: {"seeds": 10, "crossed": 9, "max_abs_roll": 0.13, "beyond": 5}}
    assert "Every run's roll stayed within the paper's ±0.0533 rad" in notes.slope_note(inside, 0.0533, EXPERT)
    text = notes.slope_note(outside, 0.0533, EXPERT)
    assert "5 of 10 runs rolled beyond" in text and "Crossed 9/10 at μ = 0.5" in text
    assert "tracks the MPC's plan" in text  # drive="mpc"
    assert "tracks the plane-parallel reference" in notes.slope_note(inside, 0.0533, {**EXPERT, "drive": "wbc"})


def test_the_energy_claim_and_its_split_follow_the_figures():
    assert notes.claim_sentence(-42.5, -52.33).startswith("The sign of the paper's claim holds")
    assert "smaller in size" in notes.claim_sentence(-42.5, -52.33)
    assert "larger in size" in notes.claim_sentence(-60.0, -52.33)
    assert notes.claim_sentence(5.0, -52.33).startswith("The paper's claim does not hold")
    assert notes.proxies_sentence({"a (x)": -1.0, "b (y)": -2.0}) == "The LegoWheel needs less on all 2 proxies."
    assert notes.proxies_sentence({"a (x)": -1.0, "b (y)": 0.8}) == "The LegoWheel needs less on a and as much or more on b."
    haa = {"RMS HAA torque (N·m)": 5.0, "RMS HFE torque (N·m)": 5.0, "RMS KFE torque (N·m)": 4.0,
           "RMS wheel torque (N·m)": 1.2}
    lw = {"RMS HAA torque (N·m)": 0.0, "RMS HFE torque (N·m)": 5.3, "RMS KFE torque (N·m)": 3.9,
          "RMS wheel torque (N·m)": 1.2}
    assert "the largest share is the HAA joints'" in notes.difference_sentence(haa, lw)
    assert "the largest share is the HFE joints'" in notes.difference_sentence(
        {**haa, "RMS HAA torque (N·m)": 0.1, "RMS HFE torque (N·m)": 9.0}, lw)


def fig9_means(rise: dict, error: dict) -> dict:
    return {n: {"rise time 10-90 % (s)": rise[n], "overshoot (%)": 1.0, "steady-state error, last 2 s (%)": error[n],
                "RMS speed error from 1 s after the step (m/s)": 0.01} for n in rise}


def test_the_fig9_note_follows_who_rises_first_and_who_stays_short():
    fast = notes.fig9_note(fig9_means({"LegoWheel": 0.13, "cp ref": 0.23, "cp plan": 0.91},
                                      {"LegoWheel": 0.3, "cp ref": 0.4, "cp plan": 5.7}), "LegoWheel", 1.0,
                           {"LegoWheel": EXPERT})
    assert "the LegoWheel tracks faster holds" in fast and "holds for the cp plan" in fast
    assert "nothing in the simulation resists rolling" in fast  # cp ref reached the command
    assert "approaches a new command gradually" not in fast
    slow = notes.fig9_note(fig9_means({"LegoWheel": 0.30, "cp ref": 0.23, "cp plan": 0.91},
                                      {"LegoWheel": 0.3, "cp ref": 3.0, "cp plan": 5.7}), "LegoWheel", 1.0,
                           {"LegoWheel": EXPERT})
    assert "rises faster than the cp plan, not than the cp ref" in slow and "holds for the cp ref and cp plan" in slow
    assert "resists rolling" not in slow and "approaches a new command gradually" in slow
    assert notes.rise_sentence({"LegoWheel": 0.5, "cp": 0.2}, "LegoWheel").endswith("does not hold here.")
    assert notes.least_sentence({"a": 7.9, "b": 0.05}, "Overshoot", " %") == "Overshoot, least first: b 0.05 % and a 7.9 %."


def test_the_turn_mechanism_names_only_what_holds():
    mpc = notes.turn_mechanism_sentence(CONTACT, EXPERT)
    assert "the paper's spot-turn gain" in mpc and "as the LegoWheel's does" not in mpc
    wbc = notes.turn_mechanism_sentence({**CONTACT, "gains": {**CONTACT["gains"], "kd_wheel": 1.0}},
                                        {**EXPERT, "drive": "wbc"})
    assert "as the LegoWheel's does" in wbc and "spot-turn gain" not in wbc


@pytest.mark.parametrize("share, ending", [(97.0, "tires' slide."), (30.0, "LegoWheel.")])
def test_turn_power_sentence(share, ending):
    assert notes.turn_power_sentence(0.8, share, 99.0).endswith(ending)
