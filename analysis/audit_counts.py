"""How many plants were sprayed 0, 1, 2 or more times: the categories every view of the audit counts."""

from __future__ import annotations

from collections import Counter
from typing import Any

LISTED = 50  # at most this many IDs are listed per category


def count_categories(counts: dict[int, int], universe: list[int]) -> dict[str, Any]:
    """How many of ``universe`` were sprayed 0, 1, 2, or more times, given spray ``counts`` per ID."""
    n = Counter(counts.get(u, 0) for u in universe)
    never = sorted(u for u in universe if counts.get(u, 0) == 0)
    more = sorted(u for u in universe if counts.get(u, 0) > 1)
    return {
        "sprayed_exactly_once": n[1],
        "sprayed_twice": n[2],
        "sprayed_more_than_once": sum(v for k, v in n.items() if k > 1),
        "never_sprayed": n[0],
        "never_sprayed_ids": never[:LISTED],
        "sprayed_more_than_once_ids": more[:LISTED],
    }
