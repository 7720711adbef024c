"""Result tables shaped like the paper's Table II (methods × budgets) and Table III (ablations).

Cells read ``RPCD/RPCA``; with ``bold_best`` the best RPCD and the best RPCA of each budget column
are bold *independently* (as in the paper), compared at the printed precision so that displayed
ties are all bold. Undefined values (``nan``) print as ``—`` and never win.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence

Results = Mapping[str, Mapping[int, "tuple[float, float] | None"]]

MISSING = "—"
FLAG = "†"  # marks an operating point whose achieved points/frame misses the budget


def _fmt(v: float | None, decimals: int) -> str:
    return MISSING if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{decimals}f}"


def _best(results: Results, budget: int, which: int, decimals: int) -> float | None:
    vals = []
    for per_budget in results.values():
        cell = per_budget.get(budget)
        if cell is not None and not math.isnan(cell[which]):
            vals.append(round(cell[which], decimals))
    return max(vals) if vals else None


def _cells(results: Results, *, budgets: Sequence[int], bold_best: bool, decimals: int,
           bold: tuple[str, str], flagged: Collection[tuple[str, int]] = ()) -> list[list[str]]:
    if decimals < 0:
        raise ValueError(f"decimals must be >= 0, got {decimals}")
    best = {(b, w): _best(results, b, w, decimals) if bold_best else None for b in budgets for w in (0, 1)}
    rows = []
    for method, per_budget in results.items():
        row = [str(method)]
        for b in budgets:
            cell = per_budget.get(b)
            parts = []
            for w in (0, 1):
                v = None if cell is None else cell[w]
                text = _fmt(v, decimals)
                if text != MISSING and best[(b, w)] is not None and round(v, decimals) == best[(b, w)]:
                    text = f"{bold[0]}{text}{bold[1]}"
                parts.append(text)
            row.append("/".join(parts) + (FLAG if (method, b) in flagged else ""))
        rows.append(row)
    return rows


def budget_header(budget: int) -> str:
    return f"∼{budget}"


def markdown_table(results: Results, *, budgets: Sequence[int], bold_best: bool = True, decimals: int = 2,
                   method_header: str = "Algorithms", caption: str | None = None,
                   notes: Sequence[str] = (), flagged: Collection[tuple[str, int]] = ()) -> str:
    """Markdown table: one row per method, one ``RPCD/RPCA`` column per budget.

    Args:
        results: ``{method: {budget: (rpcd, rpca)}}`` (a missing budget or ``None`` prints ``—/—``);
            rows keep the mapping's order.
        budgets: the column budgets (points/frame), in order.
        bold_best: bold the best RPCD and best RPCA per column (``**0.11**``).
        decimals: printed decimals (the paper: 2).
        method_header: first column's header (``"Algorithms"``; ``"Variant"`` for ablations).
        caption, notes: optional lines above / below the table.
        flagged: ``(method, budget)`` cells to mark with ``†`` (budget not met; explain in ``notes``).

    Example::

        >>> print(markdown_table({"Ours": {5000: (0.11, 0.42)}, "CA-CFAR": {5000: (0.03, 0.22)}}, budgets=[5000]))
        | Algorithms | ∼5000 |
        |---|---|
        | Ours | **0.11**/**0.42** |
        | CA-CFAR | 0.03/0.22 |
    """
    if not budgets:
        raise ValueError("budgets must not be empty")
    rows = _cells(results, budgets=budgets, bold_best=bold_best, decimals=decimals, bold=("**", "**"),
                  flagged=flagged)
    lines = [] if caption is None else [caption, ""]
    lines.append("| " + " | ".join([method_header] + [budget_header(b) for b in budgets]) + " |")
    lines.append("|" + "---|" * (len(budgets) + 1))
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    if notes:
        lines.append("")
        lines += [f"{n}" if n.startswith("*") else f"*{n}*" for n in notes]
    return "\n".join(lines)


def rich_table(results: Results, *, budgets: Sequence[int], title: str = "RPCD / RPCA at fixed point budgets",
               bold_best: bool = True, decimals: int = 2, method_header: str = "Algorithms",
               mean_points: Mapping[str, Mapping[int, float]] | None = None,
               flagged: Collection[tuple[str, int]] = ()):
    """The same table as a ``rich.table.Table`` (best values bold green) for the console.

    ``mean_points`` (``{method: {budget: achieved points/frame}}``) adds the achieved count under
    each cell.
    """
    from rich.table import Table

    table = Table(title=title)
    table.add_column(method_header, style="cyan")
    for b in budgets:
        table.add_column(budget_header(b), justify="center")
    rows = _cells(results, budgets=budgets, bold_best=bold_best, decimals=decimals,
                  bold=("[bold green]", "[/bold green]"), flagged=flagged)
    for method, row in zip(results, rows):
        if mean_points is not None:
            row = [row[0]] + [f"{cell}\n[dim]{mean_points.get(method, {}).get(b, float('nan')):.0f} pts[/dim]"
                              for cell, b in zip(row[1:], budgets)]
        table.add_row(*row)
    return table
