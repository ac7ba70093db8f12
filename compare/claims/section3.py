"""Section III: the J_r adversary, Fig. 1's percentages, and max-fuel as its cheap surrogate."""
from __future__ import annotations

import numpy as np

from compare.claims.table import DIFFERS, not_measured, row, verdict_of

# Sec. III-D and Fig. 1: the share of the J_r maximum (r = 20) that max-fuel and min-fuel attain, per p.
PAPER_FIG1 = {2: (91.0, 5.0), 3: (90.0, 1.0), 4: (78.0, 0.3)}
# The precision the paper writes them at: max-fuel "approximately" to the percent, min-fuel to one digit.
MAX_FUEL_POINTS = 5.0
MIN_FUEL_FACTOR = 2.0
# "this derivative generation can take minutes for a fixed transcription before the NLP is solved"
MINUTE_S = 60.0
# |T| within this relative margin of T_min counts as at the bound (an interior-point answer sits just inside)
AT_BOUND_RTOL = 1e-4
ADV, REF_MAX, REF_MIN = "adversarial/adversarial.json", "reference/max-fuel.json", "reference/min-fuel.json"


def _at_t_min(U, t_min: float) -> int:
    return int(np.sum(np.linalg.norm(np.asarray(U, float), axis=1) <= t_min * (1 + AT_BOUND_RTOL)))


def fig1(st) -> list:
    adv = st.get(ADV)
    where = "Sec. III-D, Fig. 1"
    if adv is None:
        return [not_measured("fig1", where, "max-fuel and min-fuel attain 91/90/78 % and 5/1/0.3 % of the J_r "
                             "maximum (p = 2, 3, 4)", "91/90/78 %; 5/1/0.3 %", st.name(ADV), st.command(ADV))]
    out = []
    for p, (pm, pn) in PAPER_FIG1.items():
        d = adv[f"p{p}"]
        m, n = d["max_fuel_pct"], d["min_fuel_pct"]
        out.append(row(f"fig1-max-fuel-p{p}", where, f"max-fuel attains ~{pm:g} % of the J_r maximum, p = {p}",
                       f"{pm:g} %", f"{m:.1f} % (J_r {d['jr_max_fuel']:.6g} of {d['jr_max']:.6g})",
                       verdict_of(abs(m - pm) <= MAX_FUEL_POINTS),
                       f"rule: within {MAX_FUEL_POINTS:g} points" + ("" if abs(m - pm) <= MAX_FUEL_POINTS else
                                                                    f"; ours is {pm - m:.1f} points lower"),
                       st.name(ADV), {"ours_pct": m, "paper_pct": pm}))
        ratio = max(n, pn) / min(n, pn)
        out.append(row(f"fig1-min-fuel-p{p}", where, f"the nominal min-fuel landing attains only ~{pn:g} % of it, p = {p}",
                       f"{pn:g} %", f"{n:.2g} % (J_r {d['jr_min_fuel']:.6g})", verdict_of(ratio <= MIN_FUEL_FACTOR),
                       f"rule: within a factor {MIN_FUEL_FACTOR:g}; ours/paper = {n / pn:.2f}; the ordering (min-fuel "
                       f"far below max-fuel) holds", st.name(ADV), {"ours_pct": n, "paper_pct": pn}))
    d2 = adv["p2"]
    floor = adv["meta"]["config"]["speed_floor"]
    local = d2["starts"]["max-fuel"]["J_r_nlp"]
    need = d2["jr_max_fuel"] / (PAPER_FIG1[2][0] / 100)
    out.append(row("fig1-p2-shortfall", where,
                   "max-fuel closely reproduces what the derivative-based objective induces (p = 2, where the speed "
                   "floor plays no part)", f"{PAPER_FIG1[2][0]:g} %",
                   f"{d2['max_fuel_pct']:.1f} %; slowest sample speed {d2['min_sample_speed']:.3f} at the maximizer, "
                   f"{d2['max_fuel_min_sample_speed']:.3f} on max-fuel (floor {floor:g})", DIFFERS,
                   f"the floor is inactive at p = 2, so the gap is the maximizer's: even the local maximizer reached "
                   f"from the max-fuel landing has J_r {local:.6g} (as the NLP samples it), of which max-fuel's "
                   f"{d2['jr_max_fuel']:.6g} is {100 * d2['jr_max_fuel'] / local:.0f} %; 91 % needs a maximizer of at "
                   f"most {need:.6g}, below the one next to max-fuel itself",
                   st.name(ADV), {"min_sample_speed": d2["min_sample_speed"], "speed_floor": floor,
                                  "local_maximizer_jr": local, "paper_maximizer_at_most": need}))
    build = {p: adv[f"p{p}"]["build"]["nlpsol_build_s"] for p in PAPER_FIG1}
    out.append(row("jr-build-minutes", "Sec. III-D", "building J_r's derivatives takes minutes per transcription",
                   "minutes", ", ".join(f"p = {p}: {s:.0f} s" for p, s in build.items()) + " (GL3, Ipopt solver objects)",
                   verdict_of(max(build.values()) >= MINUTE_S),
                   f"rule: the largest at least {MINUTE_S:g} s; Lie derivatives alone take under a second, the "
                   "Hessian of the Lagrangian takes the time", st.name(ADV), {"nlpsol_build_s": build}))
    return out


def surrogate(st) -> list:
    where = "Sec. III-D"
    claim = "max-fuel drives the landing to a sustained high-thrust, aggressive manoeuvre"
    ref, rmin = st.get(REF_MAX), st.get(REF_MIN)
    if ref is None or rmin is None:
        return [not_measured("surrogate-thrust", where, claim, "sustained high thrust", st.name(REF_MAX),
                             st.command(REF_MAX))]
    # a reference records no problem of its own: the study's, solved under the same configs, gives T_min
    prob = ref.get("problem") or (st.get("ipopt/table1.json") or {}).get("meta", {}).get("problem")
    if prob is None:
        return [not_measured("surrogate-thrust", where, claim, "sustained high thrust", st.name("ipopt/table1.json"),
                             st.command("ipopt/table1.json"))]
    t_min = prob["T_min"]
    k = len(ref["U"])
    at = _at_t_min(ref["U"], t_min)
    # the J_r maximizers (Fig. 1) the surrogate stands in for: where do their thrusts sit?
    cases = {p: st.get(f"adversarial/cases/gl3_j_r-p{p}.json") for p in PAPER_FIG1}
    jr_at = {p: _at_t_min(c["solution"]["U"], t_min) for p, c in cases.items() if c and c.get("solution")}
    jr = ("; the J_r maximizers sit at T_min too, on " + ", ".join(f"{n} of {k} (p = {p})" for p, n in jr_at.items())
          if jr_at else "")
    return [row("surrogate-thrust", where, claim, "sustained high thrust",
                f"|T| = T_min = {t_min:g} on {at} of {k} intervals; t_f = {ref['t_final']:.2f} against min-fuel's "
                f"{rmin['t_final']:.2f}", DIFFERS,
                "the best-known max-fuel landing burns its fuel by flying long (the mass flow α|T| + β over ~2.8× "
                "the min-fuel time) at the lowest thrust allowed, one high-thrust interval at the start: long and "
                "aggressive in rate, not high in thrust. The surrogate argument (high thrust → large x^(p+1)) has no "
                "support; what max-fuel shares with the J_r maximizers is the long, rotating flight, and Fig. 1's "
                "rows measure how much of J_r that buys" + jr,
                [st.name(REF_MAX), st.name(REF_MIN)] + [st.name(f"adversarial/cases/gl3_j_r-p{p}.json") for p in jr_at],
                {"intervals_at_t_min": at, "intervals": k, "t_final": ref["t_final"],
                 "t_final_min_fuel": rmin["t_final"], "jr_maximizers_at_t_min": jr_at})]


def rows(st) -> list:
    return fig1(st) + surrogate(st)

