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
    lines = [f"# Capacity plan: {result.scenario_name or 'scenario'}", "",
             f"**SLA.** {result.sla.describe()}.", ""]
    lim = ", ".join(f"{result.place(m)}: {v:.1f}" for m, v in result.limits().items())
    lines.append(f"**Cost limit** (absolute): {lim}.")
    if result.mpc_reference:
        lines.append(" Standard MPC's mean cost over seeds "
                     f"{result.seed}..{result.seed + s.cap - 1}: " + ", ".join(
                         f"{result.place(m)}: {iv.estimate:.1f} [{iv.low:.1f}, {iv.high:.1f}] "
                         f"({iv.n} valid)" for m, iv in result.mpc_reference.items()) + ".")
    seeded = result.seeded
    world = (f"**Maps** {list(result.maps)}" if seeded else
             "**World** " + ", ".join(result.place(m) for m in result.maps))
    rule = (f", rule `{result.map_rule}` (worst: the SLA must hold on every map; pooled: on "
            "their episodes together)" if len(result.maps) > 1 or seeded else "")
    lines += ["", f"{world}{rule}. **Servers** N in {list(result.n_values)}.", "",
              f"**Decisions.** A cell starts with {s.start} replications (seeds "
              f"{result.seed}, {result.seed + 1}, ...; the same for every cell and for MPC) "
              f"and gains more ({'doubling' if not s.batch else f'{s.batch} at a time'}) "
              f"until its cost and PoF intervals each lie on one side of their limits, or "
              f"{s.cap} replications (then it is undecided). "
              f"Every look uses {result.level:.2%} intervals ({s.looks} looks, Bonferroni), "
              f"so a decided cell is wrong with probability at most "
              f"{1 - result.sla.confidence:.0%}. Search: {result.strategy}.", "",
              f"**Spent**: {result.episodes} E-MPC episodes in {result.evaluations} of the "
              f"{result.grid_size} cells, and {result.mpc_episodes} standard-MPC episodes.", "",
              "## Answers", "",
              "| load | mean sojourn (ms) | answer: fewest N | status | cells evaluated |",
              "|---|---|---|---|---|"]
    for ld in result.loads:
        ans = "-" if ld.answer is None else str(ld.answer)
        st = ld.status + ("; contradicts monotonicity: " + ", ".join(
            f"feasible at N = {a}, infeasible at N = {b}" for a, b in ld.contradictions)
            if ld.contradictions else "")
        lines.append(f"| {result.label(ld.load)} | {_f(ld.load.sojourn_ms, '.2f')} | {ans} "
                     f"| {st} | {len(ld.cells)}/{ld.grid_size} |")
    lines += _sites(result)
    lines += ["", "*met*: the answer and every larger evaluated N are decided feasible and "
              "the N below it is decided infeasible; *undecided*: a cell that could change "
              "the answer is undecided at the cap (the answer, if any, is an upper bound); "
              "*none*: even the largest N is decided infeasible.", ""]
    if figure:
        lines += [f"![plan]({figure})", ""]
    lines += ["## Evidence", ""]
    for ld in result.loads:
        lines += [f"### {result.label(ld.load)}", "",
                  "| N | search order | replications | E-MPC cost mean [CI] | limit | "
                  "PoF [CI] | decision |", "|---|---|---|---|---|---|---|"]
        for c in ld.cells:
            v = c.verdict
            why = v.decision if v.decision == FEASIBLE else f"{v.decision}: {v.why}"
            lines.append(f"| {c.n_servers} | {c.order} | {c.replications} | "
                         f"{_f(v.cost.estimate, '.1f')} [{_f(v.cost.low, '.1f')}, "
                         f"{_f(v.cost.high, '.1f')}] | {_f(v.limit, '.1f')} | "
                         f"{_f(v.pof.estimate, '.2f')} [{v.pof.low:.2f}, {v.pof.high:.2f}] "
                         f"| {why} |")
            if len(c.maps) > 1:
                for m in c.maps:
                    mv = m.verdict
                    lines.append(f"| ↳ {result.place(m.map_id)} | | {m.replications} | "
                                 f"{_f(mv.cost.estimate, '.1f')} [{_f(mv.cost.low, '.1f')}, "
                                 f"{_f(mv.cost.high, '.1f')}] | {_f(mv.limit, '.1f')} | "
                                 f"{_f(mv.pof.estimate, '.2f')} [{mv.pof.low:.2f}, "
                                 f"{mv.pof.high:.2f}] | {mv.decision} |")
        lines.append("")
    lines += ["## Reproduce", "", "```bash", command, "```", ""]
    return "\n".join(lines)
