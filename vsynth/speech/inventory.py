"""Phone inventory of an aligned corpus: counts per phone and per triphone."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence

from vsynth.speech.phones import ARPABET, is_silence
from vsynth.speech.segments import Segment

__all__ = ["phone_inventory", "format_inventory"]


def phone_inventory(utterances: Iterable[Sequence[Segment]]) -> dict:
    """Count phones and triphones over utterances of phone segments.

    Silence and short pause count as the context ``sil`` of a triphone; they are not
    counted as phones of the inventory themselves.

    Returns
    -------
    dict
        ``phones`` (phone -> count, every ARPAbet phone, zeros included), ``triphones``
        (``"L-P+R"`` -> count), ``missing`` (ARPAbet phones never seen), ``n_utterances``,
        ``n_phones``, ``n_triphone_types``.
    """
    phones: Counter = Counter({p: 0 for p in ARPABET})
    tri: Counter = Counter()
    n_utt = 0
    for utt in utterances:
        n_utt += 1
        labs = [s.label if not is_silence(s.label) else "sil" for s in utt]
        # merge adjacent silences so contexts see one
        seq = [lab for i, lab in enumerate(labs) if not (lab == "sil" and i and
                                                         labs[i - 1] == "sil")]
        for i, p in enumerate(seq):
            if p == "sil":
                continue
            phones[p] += 1
            left = seq[i - 1] if i else "sil"
            right = seq[i + 1] if i + 1 < len(seq) else "sil"
            tri[f"{left}-{p}+{right}"] += 1
    return {
        "n_utterances": n_utt,
        "n_phones": int(sum(phones.values())),
        "phones": dict(sorted(phones.items())),
        "missing": [p for p in ARPABET if phones[p] == 0],
        "n_triphone_types": len(tri),
        "triphones": dict(tri.most_common()),
    }


def format_inventory(inv: dict, top: int = 20) -> str:
    """A plain-text report of :func:`phone_inventory`."""
    lines = [f"{inv['n_utterances']} utterances, {inv['n_phones']} phones, "
             f"{inv['n_triphone_types']} triphone types",
             "phones never seen: " + (" ".join(inv["missing"]) or "none"), "", "phone counts:"]
    for p, n in sorted(inv["phones"].items(), key=lambda kv: -kv[1]):
        lines.append(f"  {p:3s} {n:6d}")
    lines += ["", f"top {top} triphones:"]
    for t, n in list(inv["triphones"].items())[:top]:
        lines.append(f"  {t:14s} {n:6d}")
    return "\n".join(lines)
