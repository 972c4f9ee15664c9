"""The notes of ``scripts/reproduce_paper.py``, written from the figures a run measures.

Every function takes numbers (ours, the paper's, the model's) and returns sentences. A
statement that rests on a comparison is made only where the comparison holds; otherwise the
opposite is stated. The fixed explanations attached to a condition say why a difference of
that sign can arise and stay true whatever the size. No simulation here: the tests call these
functions with made-up figures.
"""

from __future__ import annotations

import math

G = 9.81
SQRT2 = math.sqrt(2.0)
REACHED_PCT = 2.0  # a speed step "reaches the command" when the steady-state error is within this
SIMILAR = 0.10  # two figures "match" within this fraction of the paper's

DRIVES = {
    "mpc": "the MPC plans the wheels' slide and the WBC tracks the plan",
    "wbc": "the WBC tracks the velocity reference itself, Eq. (22)'s wheel speeds over Eq. (8)'s 1 - s "
           "adapted online, and the MPC supplies the normal forces",
}
WHEEL_SPEEDS = {"reference": "the contact points' reference speeds",
                "plan": "the plan's rolling speeds 40 ms ahead"}


def num(x: float) -> str:
    """A figure in prose: three significant digits."""
    return f"{x:.3g}"


def label(metric: str) -> str:
    """A table metric as a noun in prose: ``"RMS HFE torque (N·m)"`` -> ``"RMS HFE torque"``."""
    return metric.split(" (")[0]


def listing(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def span(ratios: list[float]) -> str:
    """``"0.2-0.6 of the paper's values"``, or one value where all are the same to three digits."""
    low, high = num(min(ratios)), num(max(ratios))
    return f"×{low} the paper's values" if low == high else f"×{low} to ×{high} the paper's values"


def higher_or_lower(ours: float, ref: float) -> str:
    return "higher" if ours > ref else "lower"


def sentence(text: str) -> str:
    """Capitalise the first letter and end with a full stop."""
    text = text[0].upper() + text[1:]
    return text if text.endswith(".") else text + "."


# ----------------------------------------------------------------------- the controllers


def controller_phrase(c: dict) -> str:
    """What ran, from the controller's own settings (see ``describe_controller`` in the script)."""
    if c["kind"] == "contact_point":
        return contact_point_phrase(c)
    parts = [f"`wheel_contact=\"{c['wheel_contact']}\"`"]
    if c["wheel_contact"] == "slip":
        parts.append(f"`drive=\"{c['drive']}\"` ({DRIVES[c['drive']]})")
    if c["balance"]:
        parts.append("balance on the diagonal wheel pairs (`mpc_expert.balance`, "
                     + ("the MPC's plan: its lean and its landing wheels)" if c.get("balance_target") == "plan"
                        else "the support-line law)"))
    parts.append(f"the {c['tire_model']} tire in the MPC, R = {c['R_joint_velocity']:g} on joint velocities")
    parts.append("anti-slip control " + ("on" if c["anti_slip"] else "off"))
    return "`MPCExpert` with " + listing(parts)


def contact_point_phrase(c: dict) -> str:
    g = c["gains"]
    return (f"`ContactPointController` with the paper's impedance gains (HAA kp {g['kp_haa']:g}, kd {g['kd_haa']:g}; "
            f"HFE/KFE kp {g['kp_joint']:g}, kd {g['kd_joint']:g}; wheels kp 0, kd {g['kd_wheel']:g}), the wheels "
            f"tracking {WHEEL_SPEEDS[c['wheel_speed']]}")


def ran_with(name: str, c: dict) -> str:
    """``"The LegoWheel ran `MPCExpert` with ..., in torque mode at 500 Hz on LegoWheel-Flat-v0."``"""
    return f"{name} ran {controller_phrase(c)}, in {c['control_mode']} mode at {c['control_freq']:g} Hz on {c['env_id']}."


# --------------------------------------------------------------------- shared statements


def paper_comparison(ours: dict[str, float], paper: dict[str, float], whose: str = "our") -> str:
    """Whether ``whose`` torque figures lie below or above the paper's, and by what factor."""
    keys = [k for k in paper if k in ours and paper[k] > 0]
    ratios = [ours[k] / paper[k] for k in keys]
    below = [label(k) for k in keys if ours[k] < paper[k]]
    above = [label(k) for k in keys if ours[k] >= paper[k]]
    if not above:
        return f"All {len(keys)} of {whose} torque figures are below the paper's ({span(ratios)})."
    if not below:
        return f"All {len(keys)} of {whose} torque figures are at or above the paper's ({span(ratios)})."
    if len(above) <= len(below):
        return sentence(f"{whose} torque figures are below the paper's except the {listing(above)} ({span(ratios)})")
    return sentence(f"{whose} torque figures are at or above the paper's except the {listing(below)} ({span(ratios)})")


def rolling_resistance(vehicle: dict) -> str:
    """Why a wheel needs little torque at constant speed in the simulation, from the model's wheel joints."""
    if vehicle["wheel_damping"] == 0 and vehicle["wheel_frictionloss"] == 0:
        return ("nothing in the simulation resists rolling at constant speed (no damping or friction loss on the "
                "wheel joints, no rolling-resistance term in the tire, a rigid flat floor), while the paper's "
                "figures are hardware measurements that include drivetrain friction and rolling resistance")
    return (f"in the simulation only the wheel joints' damping ({num(vehicle['wheel_damping'])} N·m·s/rad) and "
            f"friction loss ({num(vehicle['wheel_frictionloss'])} N·m) resist rolling (the tire has no "
            "rolling-resistance term), while the paper's figures include the hardware's drivetrain and floor")


def wheel_torque_sentence(rms_wheel: float, paper_rms_wheel: float, vehicle: dict) -> str:
    """The straight-line wheel torque against the paper's, with the reason where ours is lower."""
    share = f"{num(rms_wheel)} N·m RMS against the paper's {num(paper_rms_wheel)}"
    if rms_wheel < paper_rms_wheel:
        return f"Driving straight the wheels need {share}: {rolling_resistance(vehicle)}."
    return f"Driving straight the wheels need {share}, as much as the hardware or more."


def peaks_sentence(ours: dict[str, float], paper: dict[str, float]) -> str:
    """Our peak torques against the paper's, with the reason where all are lower."""
    keys = [k for k in paper if k.startswith("max ") and k in ours and paper[k] > 0]
    above = [label(k) for k in keys if ours[k] >= paper[k]]
    ratios = [ours[k] / paper[k] for k in keys]
    if not above:
        return (f"All {len(keys)} peaks are below the paper's ({span(ratios)}): the simulation has a uniform floor, exact state and a point-contact tire with no "
                "contact-patch scrub, so nothing produces the hardware's impacts and spikes.")
    return f"At or above the paper's peaks: the {listing(above)}."


def knee_sentence(ours: float, paper: float) -> str:
    """Our RMS knee torque against the paper's."""
    if abs(ours / paper - 1) <= SIMILAR:
        return f"Our RMS KFE torque matches the paper's within {SIMILAR:.0%} ({num(ours)} against {num(paper)} N·m)."
    return (f"Our RMS KFE torque is {higher_or_lower(ours, paper)} than the paper's ({num(ours)} against "
            f"{num(paper)} N·m): the knee lever and the masses are our guesses (the paper gives neither).")


def power_share_sentence(share_pct: float) -> str:
    """How much of ∫Σ|τ·ω| dt the wheels do."""
    text = f"{share_pct:.4g} % of ∫Σ|τ·ω| dt is the wheels'"
    if share_pct >= 50:
        return text + ": at a steady turn rate on flat ground that work is dissipated in the tires' slide."
    return text + "; the legs do the rest."


# ------------------------------------------------------------------------ Tables 2 and 3


def straight_line_note(ours: dict[str, float], paper: dict[str, float], vehicle: dict, controller: dict,
                       claim_pct: float) -> str:
    """Table 2's LegoWheel column: ours against the paper's, and why they differ."""
    return " ".join([
        ran_with("The LegoWheel", controller),
        paper_comparison(ours, paper),
        wheel_torque_sentence(ours["RMS wheel torque (N·m)"], paper["RMS wheel torque (N·m)"], vehicle),
        knee_sentence(ours["RMS KFE torque (N·m)"], paper["RMS KFE torque (N·m)"]),
        f"The HAA robot's column and the paper's {claim_pct:+.2f} % energy claim: `haa_table2_straight_line.md`.",
    ])


def hip_turn_sentence(turn_hfe: float, straight_hfe: float, paper_turn_hfe: float, paper_straight_hfe: float) -> str:
    """Whether the hip carries the spot turn (its RMS torque against driving straight), ours and the paper's."""
    ours, paper = turn_hfe / straight_hfe, paper_turn_hfe / paper_straight_hfe
    figures = (f"RMS HFE torque {num(turn_hfe)} N·m in the turn against {num(straight_hfe)} driving straight, "
               f"×{num(ours)} (paper {num(paper_turn_hfe)} against {num(paper_straight_hfe)}, ×{num(paper)})")
    if ours > 1 and paper > 1:
        return (f"As on the hardware, the hip carries the turn: {figures}. Each wheel's longitudinal tire force in "
                "the slide acts below its hip, and the HFE joint holds that moment.")
    if ours > 1:
        return f"The hip carries our turn, unlike the paper's: {figures}."
    return f"Unlike on the hardware, the hip does not carry our turn: {figures}."


def tire_force_sentence(rms_wheel: float, vehicle: dict, friction: float) -> str:
    """The longitudinal tire force the wheels' RMS torque stands for, against the friction limit."""
    force = rms_wheel / vehicle["wheel_radius_m"]
    fz = vehicle["mass_kg"] * G / 4
    return (f"The wheels' RMS torque is r = {vehicle['wheel_radius_m']:g} m times an RMS longitudinal tire force "
            f"of {num(force)} N per wheel, {force / (friction * fz):.2f} μ F_z (F_z = m g / 4 = {num(fz)} N).")


def yaw_rate_sentence(mean_wz: float, command: float) -> str:
    error = 100 * (mean_wz / command - 1)
    return f"Mean yaw rate in the window {mean_wz:.3f} rad/s for {command:g} commanded ({error:+.2f} %)."


def spot_turn_note(turn: dict[str, float], straight: dict[str, float], paper_turn: dict[str, float],
                   paper_straight: dict[str, float], vehicle: dict, controller: dict, friction: float,
                   command_wz: float, claim_pct: float) -> str:
    """Table 3's LegoWheel column: ours against the paper's and against driving straight."""
    hfe, kfe, wheel = "RMS HFE torque (N·m)", "RMS KFE torque (N·m)", "RMS wheel torque (N·m)"
    return " ".join([
        ran_with("The LegoWheel", controller),
        yaw_rate_sentence(turn["mean yaw rate in the window (rad/s)"], command_wz),
        hip_turn_sentence(turn[hfe], straight[hfe], paper_turn[hfe], paper_straight[hfe]),
        tire_force_sentence(turn[wheel], vehicle, friction),
        f"The paper's RMS wheel torque is {num(paper_turn[wheel])} N·m against our {num(turn[wheel])}.",
        knee_sentence(turn[kfe], paper_turn[kfe]),
        peaks_sentence(turn, paper_turn),
        power_share_sentence(turn["wheels' share of ∫Σ|τ·ω| dt (%)"]),
        f"The HAA robot's column and the paper's {claim_pct:+.2f} % energy claim: `haa_table3_spot_turn.md`.",
    ])


# ----------------------------------------------------------------------------- Table 1

TABLE1_METRICS = ("roll variation (rad)", "pitch variation (rad)", "RMS HFE torque (N·m)", "RMS KFE torque (N·m)")


def ordering_sentence(trot: dict[str, float], stance: dict[str, float], paper_swing: dict[str, float],
                      paper_stance: dict[str, float]) -> str:
    """Whether the trot moves and loads the vehicle more than all-stance driving, ours against the paper's."""
    agree = [label(m) for m in TABLE1_METRICS if (trot[m] > stance[m]) == (paper_swing[m] > paper_stance[m])]
    differ = [f"{label(m)} ({'more' if trot[m] > stance[m] else 'less'} in our trot: {num(trot[m])} against "
              f"{num(stance[m])})" for m in TABLE1_METRICS if (trot[m] > stance[m]) != (paper_swing[m] > paper_stance[m])]
    if not differ:
        return ("The paper's ordering holds for all four figures: against all-stance driving with the same controller "
                "the trot moves roll and pitch more and loads hip and knee more.")
    if not agree:
        return "The paper's ordering holds for none of the four figures: " + listing(differ) + "."
    return f"The paper's ordering holds for the {listing(agree)}, not for the {listing(differ)}."


def knee_two_legs_sentence(trot_kfe: float, stance_kfe: float, paper_swing_kfe: float, paper_stance_kfe: float) -> str:
    """The trot's knee-torque ratio against √2, the ratio of carrying the weight on two legs instead of four."""
    ours, paper = trot_kfe / stance_kfe, paper_swing_kfe / paper_stance_kfe
    relation = "above" if ours > SQRT2 else "below"
    return (f"With the weight on two legs instead of four the knees' RMS torque would grow ×√2 = {SQRT2:.2f} at an "
            f"unchanged posture (the swing legs carry almost nothing); ours grows ×{num(ours)}, {relation} that "
            f"(paper ×{num(paper)}).")


def variation_factors(ours: dict[str, float], paper: dict[str, float]) -> tuple[float, float]:
    """Roll and pitch variation as factors of the paper's."""
    roll, pitch = TABLE1_METRICS[:2]
    return ours[roll] / paper[roll], ours[pitch] / paper[pitch]


def variation_sentence(trot: dict[str, float], stance: dict[str, float], paper_swing: dict[str, float],
                       paper_stance: dict[str, float]) -> str:
    """Roll and pitch variation of both runs against the paper's, with the reason where all are smaller."""
    f_trot, f_stance = variation_factors(trot, paper_swing), variation_factors(stance, paper_stance)
    text = (f"Against the paper's, roll and pitch vary ×{num(f_trot[0])} and ×{num(f_trot[1])} in the trot and "
            f"×{num(f_stance[0])} and ×{num(f_stance[1])} in all-stance driving with the same controller")
    if max(*f_trot, *f_stance) < 1:
        return (text + ": the simulation has a flat rigid floor, no sensor noise and exact state, and the paper's "
                "hardware variation includes estimation noise and floor irregularities.")
    return text + "."


def trot_note(means: dict[str, dict[str, float]], paper_swing: dict[str, float], paper_stance: dict[str, float],
              vehicle: dict, controllers: dict[str, dict]) -> str:
    """Table 1: the trot against all-stance driving. ``means`` by run: ``"trot"``, ``"same"`` (all-stance with
    the trot's controller), ``"default"`` (all-stance with the default expert)."""
    trot, same = means["trot"], means["same"]
    kfe = "RMS KFE torque (N·m)"
    parts = [ordering_sentence(trot, same, paper_swing, paper_stance),
             knee_two_legs_sentence(trot[kfe], same[kfe], paper_swing[kfe], paper_stance[kfe]),
             variation_sentence(trot, same, paper_swing, paper_stance),
             f"Our {vehicle['mass_kg']:.1f} kg vehicle's masses and knee lever are guesses (the paper gives neither "
             "mass nor geometry beyond leg length and wheel size)."]
    trot_controller = controllers["trot"]
    if trot_controller["kind"] == "expert" and trot_controller["balance"]:
        parts.append("The MPC's plan balances the trot on each diagonal pair: the WBC tracks the plan's lean and "
                     "lands the swinging wheels where the plan puts them (docs/wbc.md, \"Trot\"; with a frozen plan "
                     "it tips, docs/ablation.md)." if trot_controller.get("balance_target") == "plan" else
                     "The trot balances on each diagonal pair with `mpc_expert.balance`'s support-line law "
                     "(docs/wbc.md, \"Trot\").")
    return " ".join(parts)


def table1_runs_sentence(controllers: dict[str, dict]) -> str:
    """What each of Table 1's three runs ran."""
    same = ("Leg standing with the trot's controller ran the same settings, the trot scheduled after the window."
            if controllers["same"] == controllers["trot"] else
            ran_with("Leg standing with the trot's controller (the trot scheduled after the window)", controllers["same"]))
    return " ".join([ran_with("The trot", controllers["trot"]), same,
                     ran_with("Leg standing with the default expert", controllers["default"])])


# ------------------------------------------------------------------------------ Fig. 8


def slope_note(runs: dict[float, dict], bound: float, controller: dict) -> str:
    """Fig. 8. ``runs`` by friction: ``seeds``, ``crossed``, ``max_abs_roll`` (over all runs) and
    ``beyond`` (runs whose |roll| exceeded ``bound``)."""
    crossed = listing([f"{r['crossed']}/{r['seeds']} at μ = {mu:g}" for mu, r in runs.items()])
    worst = max(r["max_abs_roll"] for r in runs.values())
    beyond = sum(r["beyond"] for r in runs.values())
    total = sum(r["seeds"] for r in runs.values())
    if beyond == 0:
        roll = (f"Every run's roll stayed within the paper's ±{bound:g} rad: max |roll| {num(worst)} rad, "
                f"×{num(worst / bound)} of the bound; the simulation has exact state, no sensor noise and a "
                "perfectly uniform ramp.")
    else:
        roll = f"{beyond} of {total} runs rolled beyond the paper's ±{bound:g} rad (max |roll| {num(worst)} rad)."
    tracked = ("the MPC's plan, whose reference attitude and height are the plane's" if controller.get("drive") == "mpc"
               else "the plane-parallel reference attitude and height")
    return " ".join([
        ran_with("The LegoWheel", controller),
        "Perception-free: the MPC fits a ground plane through the four wheel centres at every call; its "
        "normal-velocity rows, tire frame and friction cones use that plane, and the WBC uses the measured "
        f"contact normals and tracks {tracked}.",
        f"Crossed {crossed}.", roll])


# ------------------------------------------------------------------- Tables 2-3, both robots

KINDS = ("HAA", "HFE", "KFE", "wheel")


def claim_sentence(ours_pct: float, claim_pct: float) -> str:
    """Our energy change on the paper's proxy against the paper's claim."""
    if (ours_pct < 0) == (claim_pct < 0):
        size = "smaller" if abs(ours_pct) < abs(claim_pct) else "larger"
        return (f"The sign of the paper's claim holds on its proxy: {ours_pct:+.2f} % against {claim_pct:+.2f} %, "
                f"{size} in size.")
    return f"The paper's claim does not hold here: {ours_pct:+.2f} % on its proxy against {claim_pct:+.2f} %."


def proxies_sentence(changes: dict[str, float]) -> str:
    """Which energy proxies favour the LegoWheel."""
    less = [label(k) for k, v in changes.items() if v < 0]
    more = [label(k) for k, v in changes.items() if v >= 0]
    if not more:
        return f"The LegoWheel needs less on all {len(changes)} proxies."
    if not less:
        return f"The LegoWheel needs as much or more on all {len(changes)} proxies."
    return f"The LegoWheel needs less on {listing(less)} and as much or more on {listing(more)}."


def difference_sentence(haa: dict[str, float], lw: dict[str, float]) -> str:
    """The difference in Σ RMS torque, split by joint kind, and which kind gives most of it."""
    diffs = {k: haa.get(f"RMS {k} torque (N·m)", 0.0) - lw.get(f"RMS {k} torque (N·m)", 0.0) for k in KINDS}
    total = sum(diffs.values())
    parts = listing([f"{k} {d:+.3g}" for k, d in diffs.items()])
    largest = max(diffs, key=lambda k: abs(diffs[k]))
    return (f"Of the difference in Σ RMS torque (HAA robot minus LegoWheel, {total:+.3g} N·m) the joint kinds give "
            f"{parts} N·m; the largest share is the {largest} joints'.")


def haa_joint_sentence(haa: dict[str, float], paper_haa: dict[str, float], torque_limit: float) -> str:
    """The HAA joints' RMS and peak torque against the paper's and the motor limit."""
    rms, peak = haa["RMS HAA torque (N·m)"], haa["max HAA torque (N·m)"]
    paper_peak = paper_haa["max HAA torque (N·m)"]
    text = (f"The HAA joints need {num(rms)} N·m RMS, peak {num(peak)} (paper {num(paper_haa['RMS HAA torque (N·m)'])},"
            f" peak {num(paper_peak)}{', the motor limit' if paper_peak >= torque_limit else ''})")
    if peak < paper_peak:
        return (text + f"; ours stay below the {torque_limit:g} N·m limit: on a uniform floor with exact state "
                "nothing produces the hardware's impacts.")
    return text + "."


def turn_power_sentence(change_pct: float, haa_share: float, lw_share: float) -> str:
    """∫Σ|τ·ω| of the two robots in the spot turn, and whose it is."""
    text = (f"∫Σ|τ·ω| dt changes by {change_pct:+.2f} %; the wheels do {haa_share:.4g} % of it on the HAA robot and "
            f"{lw_share:.4g} % on the LegoWheel")
    if min(haa_share, lw_share) >= 50:
        return text + ", work dissipated in the tires' slide."
    return text + "."


PAPER_SPOT_TURN_KD = 3.0  # the paper's wheel gain for the HAA robot's spot turn (Section 4.9)


def turn_mechanism_sentence(haa: dict, legowheel: dict) -> str:
    """How the contact-point controller turns (its design, no measured figures)."""
    kd = haa["gains"]["kd_wheel"]
    like = ", as the LegoWheel's does" if legowheel.get("drive") == "wbc" else ""
    gain = ", the paper's spot-turn gain" if kd == PAPER_SPOT_TURN_KD else ""
    return ("Both robots skid-steer (HAA cannot steer a wheel). While turning the contact-point MPC drops its "
            f"no-sideways-slip row and the WBC pins the tangential contact forces to the tires' current ones{like}; "
            f"the wheels' speed loop (kd {kd:g}{gain}) tracks the contact points' reference speeds, and a yaw-rate "
            "loop on the command (ours: the contact-point model has no slip) brings the measured rate to the "
            "commanded one.")


def haa_note(manoeuvre: str, haa: dict[str, float], lw: dict[str, float], paper_haa: dict[str, float],
             paper_lw: dict[str, float], changes: dict[str, float], claim_pct: float, vehicle: dict,
             controllers: dict[str, dict], sum_rms_key: str) -> str:
    """Tables 2 and 3 with both robots: ``haa`` and ``lw`` are the seed means, ``changes`` the energy change
    (%) per proxy, LegoWheel against the HAA robot."""
    parts = [ran_with("The HAA robot", controllers["haa"]), ran_with("The LegoWheel", controllers["legowheel"]),
             "The paper's energy figure is the sum of the RMS torques over the joint kinds (it reproduces both of "
             "its percentages from its own tables).",
             claim_sentence(changes[sum_rms_key], claim_pct), proxies_sentence(changes),
             difference_sentence(haa, lw),
             paper_comparison(haa, paper_haa, "the HAA robot's"), paper_comparison(lw, paper_lw, "the LegoWheel's"),
             haa_joint_sentence(haa, paper_haa, vehicle["torque_limit_Nm"])]
    if manoeuvre == "straight":
        parts.append(wheel_torque_sentence(lw["RMS wheel torque (N·m)"], paper_lw["RMS wheel torque (N·m)"], vehicle))
    else:
        share = "wheels' share of ∫Σ|τ·ω| dt (%)"
        parts += [turn_mechanism_sentence(controllers["haa"], controllers["legowheel"]),
                  f"Mean yaw rate {haa['mean yaw rate (rad/s)']:.3f} rad/s (HAA robot) and "
                  f"{lw['mean yaw rate (rad/s)']:.3f} rad/s (LegoWheel).",
                  turn_power_sentence(changes["∫Σ|τ·ω| dt (J)"], haa[share], lw[share])]
    return " ".join(parts)


# ------------------------------------------------------------------------------ Fig. 9


def rise_sentence(rise: dict[str, float], ours: str) -> str:
    """Which controller rises fastest, and whether the paper's "the LegoWheel tracked faster" holds."""
    order = sorted(rise, key=rise.get)
    times = listing([f"{name} {rise[name]:.3g} s" for name in order])
    slower = [n for n in rise if n != ours and rise[n] > rise[ours]]
    faster = [n for n in rise if n != ours and rise[n] <= rise[ours]]
    if not faster:
        verdict = "the paper's finding that the LegoWheel tracks faster holds"
    elif slower:
        verdict = f"the {ours} rises faster than the {listing(slower)}, not than the {listing(faster)}"
    else:
        verdict = "the paper's finding that the LegoWheel tracks faster does not hold here"
    return f"Rise time 10-90 %, fastest first: {times}; {verdict}."


def steady_state_sentence(error_pct: dict[str, float], ours: str) -> str:
    """Which controllers reach the commanded speed (within ``REACHED_PCT``) and which stay short."""
    reached = [n for n, e in error_pct.items() if abs(e) <= REACHED_PCT]
    short = [f"the {n} ({e:+.2f} %)" for n, e in error_pct.items() if abs(e) > REACHED_PCT]
    text = f"Within {REACHED_PCT:g} % of the command over the last 2 s: " + (listing(reached) if reached else "none")
    if short:
        text += "; short of it: " + listing(short)
    contact_short = [n for n, e in error_pct.items() if n != ours and abs(e) > REACHED_PCT]
    if contact_short:
        text += f". The paper's \"failed to achieve the desired speed\" holds for the {listing(contact_short)}"
    else:
        text += ". The paper's \"failed to achieve the desired speed\" does not hold for any contact-point variant here"
    return text + "."


RISE, OVERSHOOT = "rise time 10-90 % (s)", "overshoot (%)"
STEADY, RMS_ERROR = "steady-state error, last 2 s (%)", "RMS speed error from 1 s after the step (m/s)"


def least_sentence(values: dict[str, float], what: str, unit: str) -> str:
    """Which run has the least of ``what``, with every run's value."""
    order = sorted(values, key=values.get)
    return f"{what}, least first: " + listing([f"{n} {values[n]:.3g}{unit}" for n in order]) + "."


def fig9_note(means: dict[str, dict[str, float]], ours: str, kd_wheel: float, controllers: dict[str, dict]) -> str:
    """Fig. 9: the speed step; ``means`` by run name (``ours`` names the LegoWheel's), the seed means of the
    table's metrics."""
    pick = lambda k: {n: m[k] for n, m in means.items()}  # noqa: E731
    rise = pick(RISE)
    parts = [f"The paper (hardware, tile floor): the contact-point controller \"failed to achieve the desired "
             f"speed\" even with high wheel-speed gains, while the LegoWheel's wheel dynamics and feed-forward torque "
             f"tracked it faster. Here the {ours} ran {controller_phrase(controllers[ours])}.",
             rise_sentence(rise, ours), least_sentence(pick(OVERSHOOT), "Overshoot", " %"),
             least_sentence(pick(RMS_ERROR), "RMS speed error from 1 s after the step", " m/s"),
             steady_state_sentence(pick(STEADY), ours)]
    if controllers[ours].get("drive") == "mpc" and min(rise, key=rise.get) != ours:
        parts.append(f"The {ours}'s speed follows its MPC plan (`drive=\"mpc\"`), which approaches a new command "
                     "gradually.")
    if any(n != ours and abs(e) <= REACHED_PCT for n, e in pick(STEADY).items()):
        parts.append(f"A contact-point controller's wheels (kp 0, kd {kd_wheel:g} N·m·s/rad) reach the speed here "
                     "because they need only the torque that accelerates the vehicle: nothing in the simulation "
                     "resists rolling.")
    return " ".join(parts)
