"""Success-rate arithmetic: counts, rates, Wilson score intervals, the exact McNemar test, and an
interval for the difference of two methods run on the same episodes."""
from __future__ import annotations

import math
from dataclasses import dataclass

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, episodes: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate; (0, 1) when there are no episodes.

    Wilson rather than the normal approximation: with 50 episodes and rates near 0.9 the normal
    interval runs past 1, Wilson stays inside [0, 1] and keeps its coverage.
    """
    if episodes < 0 or successes < 0 or successes > episodes:
        raise ValueError(f"need 0 <= successes <= episodes, got successes={successes}, episodes={episodes}")
    if episodes == 0:
        return (0.0, 1.0)
    p = successes / episodes
    denom = 1.0 + z * z / episodes
    centre = (p + z * z / (2 * episodes)) / denom
    half = z * math.sqrt(p * (1 - p) / episodes + z * z / (4 * episodes * episodes)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class FamilyResult:
    episodes: int
    successes: int
    mean_steps: float

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    def to_json(self) -> dict:
        lo, hi = wilson_interval(self.successes, self.episodes)
        return {"episodes": self.episodes, "successes": self.successes,
                "success_rate": round(self.success_rate, 4), "ci95": [round(lo, 4), round(hi, 4)],
                "mean_steps": round(self.mean_steps, 2)}


def summarise(outcomes: list[tuple[str, bool, int]]) -> dict[str, FamilyResult]:
    """(family, success, steps) per episode -> FamilyResult per family, in first-seen order."""
    grouped: dict[str, list[tuple[bool, int]]] = {}
    for family, success, steps in outcomes:
        grouped.setdefault(family, []).append((bool(success), int(steps)))
    return {
        family: FamilyResult(len(rows), sum(s for s, _ in rows), sum(n for _, n in rows) / len(rows))
        for family, rows in grouped.items()
    }


def mean_rate(results: dict[str, FamilyResult], families) -> float | None:
    """Unweighted mean of per-family rates (the paper's "avg"); None if a family is missing."""
    rates = [results[f].success_rate for f in families if f in results]
    if len(rates) != len(tuple(families)):
        return None
    return sum(rates) / len(rates)


def mcnemar_exact(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar p-value for two methods run on the same episodes.

    only_first / only_second: episodes that one method solved and the other did not. Episodes both
    solved or both failed say nothing about which is better; under "equally good" each discordant
    episode is a fair coin, so p = P(a split at least this uneven) under Binomial(b + c, 1/2).
    """
    if only_first < 0 or only_second < 0:
        raise ValueError(f"need non-negative episode counts, got only_first={only_first}, only_second={only_second}")
    n, k = only_first + only_second, min(only_first, only_second)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def paired_difference_interval(only_first: int, only_second: int, episodes: int,
                               z: float = Z95) -> tuple[float, float]:
    """95 % interval for rate(first) - rate(second) of two methods run on the same `episodes`
    episodes, of which `only_first` / `only_second` were solved by one method alone.

    The adjusted Wald interval for matched pairs (Agresti & Min 2005, "Wald+2": half an episode
    added to each cell of the 2x2 table), cut to [-1, 1]. Why: McNemar's p says whether the split
    is uneven, not how large the difference may be; "LCB not below oracle-language" is a question
    of the lower limit. The plain Wald interval is too narrow with few discordant episodes.
    """
    if only_first < 0 or only_second < 0 or only_first + only_second > episodes:
        raise ValueError(f"need non-negative counts with only_first + only_second <= episodes, got "
                         f"only_first={only_first}, only_second={only_second}, episodes={episodes}")
    n = episodes + 2
    diff = (only_first - only_second) / n
    se = math.sqrt((only_first + only_second + 1) - (only_first - only_second) ** 2 / n) / n
    return (max(-1.0, diff - z * se), min(1.0, diff + z * se))
