"""Per-challenge outcomes, compactly: one challenge table per seed, one 0/1 string per evaluation.

Every policy of a seed drives the same challenges (same tracks, starts and weather seeds); ``compact``
checks that and refuses a seed whose evaluations disagree, because a comparison over different
challenges would not be paired. ``passed`` strings read "1" for a challenge done, "0" for one failed, in
the order of the seed's table.
"""

from __future__ import annotations

from collections.abc import Iterable

FIELDS = ("track_seed", "route", "index", "kind", "detail", "s")


class ChallengeMismatchError(ValueError):
    """Two evaluations of one seed drove different challenges."""


def challenge_key(o: dict) -> tuple:
    return (o["track_seed"], o["route"], o["index"], o["kind"], o["detail"])


def compact(rows: Iterable[dict]) -> tuple[dict[str, list[list]], list[dict]]:
    """(challenge table per seed, rows with ``passed`` strings instead of ``outcomes`` lists)."""
    tables: dict[int, list[dict]] = {}
    out: list[dict] = []
    for r in rows:
        outcomes = r["outcomes"]
        first = tables.setdefault(r["seed"], outcomes)
        if [challenge_key(o) for o in outcomes] != [challenge_key(o) for o in first]:
            raise ChallengeMismatchError(
                f"seed {r['seed']}: {r['policy_id']} in {r['weather']} drove other challenges than the seed's first "
                "evaluation; its comparisons would not be paired"
            )
        row = {k: v for k, v in r.items() if k != "outcomes"}
        row["passed"] = "".join("1" if o["passed"] else "0" for o in outcomes)
        out.append(row)
    table = {str(s): [[o[f] for f in FIELDS] for o in t] for s, t in sorted(tables.items())}
    return table, out


def expand(table: dict[str, list[list]], row: dict) -> list[dict]:
    """The outcomes of a compact row, as ``sim.evaluate`` wrote them."""
    chal = table[str(row["seed"])]
    if len(chal) != len(row["passed"]):
        raise ChallengeMismatchError(f"seed {row['seed']}: {len(row['passed'])} outcomes for {len(chal)} challenges")
    return [{**dict(zip(FIELDS, c, strict=True)), "passed": p == "1"} for c, p in zip(chal, row["passed"], strict=True)]
