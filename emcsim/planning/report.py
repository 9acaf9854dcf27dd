"""A capacity plan as a Markdown report (``emcsim plan ... --report plan.md``).

The report states the SLA and how cells were decided, the answer per load with its
status, every evaluated cell's evidence (per map when there are several), the figure, the
episodes spent, and the command that reproduces the plan.
"""

from __future__ import annotations

import math

from emcsim.planning.result import PlanResult
from emcsim.planning.verdict import FEASIBLE

__all__ = ["plan_report"]


def _f(x: float, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _sites(result: PlanResult) -> list[str]:
    """With ``network.placement = "sites"``: the sites each answer equips, and each N's
    (``result.extra["sites"]``, :func:`emcsim.network.layout.plan_sites`)."""
    sites = result.extra.get("sites")
    if not sites:
        return []
    out = ["", "**Sites.** N counts the district's own sites, taken in their ranking order "
           "(greedy coverage of the routes) or in the order of `network.sites`; each N "
           "equips the first N:", ""]
    for m, per_n in sites.items():
        where = f"{result.place(int(m))}: " if len(sites) > 1 else ""
        answers = [ld.answer for ld in result.loads if ld.answer is not None]
        for n in sorted({*answers}):
            out.append(f"- {where}the answer N = {n} equips "
                       + ", ".join(f"`{x}`" for x in per_n.get(str(n), [])))
        top = max(per_n, key=int)
        out.append(f"- {where}ranking up to N = {top}: "
                   + ", ".join(f"`{x}`" for x in per_n[top]))
    return out


def plan_report(result: PlanResult, *, figure: str | None, command: str) -> str:
    """The Markdown text of ``result``.

    Parameters
    ----------
    result : PlanResult
    figure : str, optional
        The figure's path relative to the report (embedded when given).
    command : str
        The command line that reproduces the plan.
    """
    s = result.schedule
    conf = f"{result.confidence:.0%}"
    lines = [f"# Capacity plan: {result.scenario_name or 'scenario'}", "",
             f"**SLA.** {result.sla.describe()}.", ""]
    lim = ", ".join(f"{result.reference_name(m)}: {_f(v, '.1f')}"
                    for m, v in result.limits().items())
    lines.append(f"**Cost limit** (on the references' longest runs): {lim}.")
    for name, refs in (("Standard MPC", result.mpc_reference),
                       (f"MPC with c = {result.sla.reference_c}", result.rich_reference)):
        if refs and any(iv.n for iv in refs.values()):  # a reference the SLA ran
            lines.append(f" {name}'s mean cost: " + ", ".join(
                f"{result.reference_name(m)}: {iv.estimate:.1f} [{iv.low:.1f}, {iv.high:.1f}] "
                f"({iv.n} valid)" for m, iv in refs.items()) + ".")
    if result.tolerances:
        lines.append(" **Tolerance** (cost units): " + "; ".join(
            f"{result.reference_name(m)}: " + ", ".join(f"{k} {v:.1f}" for k, v in t.items())
            for m, t in result.tolerances.items() if t) + ".")
    seeded = result.seeded
    world = (f"**Maps** {list(result.maps)}" if seeded else
             "**World** " + ", ".join(result.place(m) for m in result.maps))
    rule = (f", rule `{result.map_rule}` (worst: the SLA must hold on every map; pooled: on "
            "their episodes together)" if len(result.maps) > 1 or seeded else "")
    cap = "" if s.cap is None else f" (at most {s.cap}: a cell it stops is undecided)"
    pr = result.pairing()
    paired = (f" Relative limits are tested paired: standard MPC runs on {result.mpc_ratio} "
              "times each cell's seeds, and every test's interval is of E-MPC's mean minus "
              "the limit on the same seeds, so the limit's uncertainty is inside it. The "
              "correlation of E-MPC and MPC on a seed was "
              f"{_f(pr['correlation']['median'], '.2f')} (median over the cells; "
              f"{_f(pr['correlation']['min'], '.2f')} to "
              f"{_f(pr['correlation']['max'], '.2f')}), which saved "
              f"{_f(100 * pr['variance_saved']['median'], '.0f')} % of the variance of "
              "independent samples of the same sizes (median)."
              if result.mpc_ratio else "")
    step = "doubling" if not s.batch else f"{s.batch} at a time"
    lines += ["", f"{world}{rule}. **Servers** N in {list(result.n_values)}.", "",
              f"**Decisions.** A cell starts with {s.start} replications (seeds "
              f"{result.seed}, {result.seed + 1}, ...; the same for every cell and for the "
              f"references) and gains more ({step}) "
              "until each constraint's interval lies on one side of its limit (feasible, "
              "infeasible) or holds it within the tolerance (within tolerance), by its bound "
              f"at the latest (Stein's size from its first stage){cap}.{paired} "
              f"**Confidence.** {conf} on each load's answer: "
              f"{result.spending.describe() if result.spending else ''}. "
              f"Within tolerance counts as "
              f"{'meeting' if result.sla.within_tolerance == 'meets' else 'failing'}. "
              f"Search: {result.strategy}.", "",
              f"**Spent**: {result.spent()} in {result.evaluations} of the "
              f"{result.grid_size} cells.", "",
              "## Answers", "",
              f"| load | mean sojourn (ms) | N* | fewest N meeting the SLA ({conf}) | status "
              "| cells evaluated |",
              "|---|---|---|---|---|---|"]
    for ld in result.loads:
        ans = "-" if ld.answer is None else str(ld.answer)
        st = ld.status + ("; contradicts monotonicity: " + ", ".join(
            f"feasible at N = {a}, infeasible at N = {b}" for a, b in ld.contradictions)
            if ld.contradictions else "")
        soj = _f(ld.load.sojourn_ms, ".2f") if ld.load.lam > 0 else "-"  # no background
        lines.append(f"| {result.label(ld.load)} | {soj} | {ans} "
                     f"| {ld.interval(result.n_values)} | {st} | "
                     f"{len(ld.cells)}/{ld.grid_size} |")
    lines += _sites(result)
    lines += ["", "*N\\**: the fewest evaluated N from which every larger evaluated N meets "
              "the SLA; the interval holds the fewest N that meets it, with the stated "
              "confidence (`> N` above the grid); *met*: there is an N\\*; *none*: even the "
              "largest N is decided infeasible; *undecided*: neither.", ""]
    if figure:
        lines += [f"![plan]({figure})", ""]
    lines += ["## Answers in words", ""] + [
        f"- {result.label(ld.load)}: {ld.sentence(result.n_values, result.confidence)}."
        for ld in result.loads] + ["", "## Evidence", ""]
    for ld in result.loads:
        lines += [f"### {result.label(ld.load)}", "",
                  "| N | search order | replications (bound) | E-MPC cost mean [CI] | limit "
                  "| margin [CI] | correlation with MPC | PoF [CI] | decision |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for c in ld.cells:
            v = c.verdict
            why = v.decision if v.decision == FEASIBLE else f"{v.decision}: {v.why}"
            mg = "-" if v.margin is None else (f"{v.margin.estimate:+.1f} ["
                                               f"{v.margin.low:+.1f}, {v.margin.high:+.1f}]")
            lines.append(f"| {c.n_servers} | {c.order} | {c.replications} "
                         f"({_f(v.bound, 'd')}) | "
                         f"{_f(v.cost.estimate, '.1f')} [{_f(v.cost.low, '.1f')}, "
                         f"{_f(v.cost.high, '.1f')}] | {_f(v.limit, '.1f')} | {mg} | "
                         f"{_f(v.correlation, '.2f')} | "
                         f"{_f(v.pof.estimate, '.2f')} [{v.pof.low:.2f}, {v.pof.high:.2f}] "
                         f"| {why} |")
            if len(c.maps) > 1:
                for m in c.maps:
                    mv = m.verdict
                    mm = "-" if mv.margin is None else (
                        f"{mv.margin.estimate:+.1f} [{mv.margin.low:+.1f}, "
                        f"{mv.margin.high:+.1f}]")
                    lines.append(f"| ↳ {result.place(m.map_id)} | | {m.replications} "
                                 f"({_f(mv.bound, 'd')}) | "
                                 f"{_f(mv.cost.estimate, '.1f')} [{_f(mv.cost.low, '.1f')}, "
                                 f"{_f(mv.cost.high, '.1f')}] | {_f(mv.limit, '.1f')} | {mm} | "
                                 f"{_f(mv.correlation, '.2f')} | "
                                 f"{_f(mv.pof.estimate, '.2f')} [{mv.pof.low:.2f}, "
                                 f"{mv.pof.high:.2f}] | {mv.decision} |")
        lines.append("")
    lines += ["## Reproduce", "", "```bash", command, "```", ""]
    return "\n".join(lines)
