"""The weights console: every feature's weight as a bar, grouped, and what each take did.

Pure functions of weight dictionaries ({'running/goal': 0.01, ...}) to HTML, so the page and
the tests render the same thing (docs/teaching.md#the-weights-console).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import html
import math

__all__ = ['DECADES', 'WeightVersion', 'console_html', 'feature_group', 'group_features']

#: Bars are logarithmic over this many decades below the largest weight: the learned weights
#: span 1e-4 to 1, which linear bars would show as one bar and empty space.
DECADES = 6.0
#: Group order on the page.
GROUPS = ('goal', 'regularisation', 'obstacles')


@dataclass(frozen=True)
class WeightVersion:
    """One weight vector the learner published.

    Attributes:
        version: its number, counted by the page from 1.
        weights: {feature name: weight}.
        take: id of the take that was the newest when it was learned ('' if none).
    """

    version: int
    weights: Mapping[str, float]
    take: str = ''


def feature_group(name: str) -> tuple[str, str]:
    """(group, label) of a feature name such as 'running/obstacle_iiwa_link_4_pillar'.

    Groups: 'goal', 'regularisation' (state and control regularisation, anything else), and
    'obstacles: <link>' for obstacle terms, whose label is the rest of the name (the box, or
    '' for a term aggregated over every box).
    """
    phase, _, short = name.partition('/')
    if not short:
        phase, short = '', phase
    if short.startswith('goal'):
        return 'goal', f'{phase} {short}'.strip()
    if short.startswith('obstacle_'):
        rest = short[len('obstacle_'):]
        link, box = _split_link(rest)
        return f'obstacles: {link}', f'{phase} {box}'.strip()
    return 'regularisation', f'{phase} {short}'.strip()


def _split_link(rest: str) -> tuple[str, str]:
    """'iiwa_link_4_pillar' -> ('iiwa_link_4', 'pillar'); a link name ends with its number."""
    parts = rest.split('_')
    for i in range(len(parts) - 1, -1, -1):
        if parts[i].isdigit():
            return '_'.join(parts[:i + 1]), '_'.join(parts[i + 1:])
    return rest, ''


def group_features(names: Sequence[str]) -> list[tuple[str, list[str]]]:
    """[(group, [names...]), ...] in page order: goal, regularisation, obstacles per link."""
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(feature_group(name)[0], []).append(name)

    def order(group: str) -> tuple[int, str]:
        head = group.split(':')[0]
        return (GROUPS.index(head) if head in GROUPS else len(GROUPS), group)
    return [(g, groups[g]) for g in sorted(groups, key=order)]


def bar_fraction(weight: float, largest: float) -> float:
    """Return the length in [0, 1] of a bar: log10(w / largest) over DECADES, 0 for w = 0."""
    if largest <= 0.0 or weight <= 0.0:
        return 0.0
    return min(1.0, max(0.0, 1.0 + math.log10(weight / largest) / DECADES))


def _change(new: float, old: float | None) -> str:
    """Say how a take moved one weight: 'x2.1', '/3.0', '=' (within 5 %), '' without a before."""
    if old is None:
        return ''
    if old <= 0.0 or new <= 0.0:
        return '=' if old == new else ('new' if old <= 0.0 else 'off')
    ratio = new / old
    if abs(math.log(ratio)) < math.log(1.05):
        return '='
    return f'x{ratio:.2g}' if ratio > 1.0 else f'/{1.0 / ratio:.2g}'


def console_html(versions: Sequence[WeightVersion], *, current: int | None = None) -> str:
    """Render the console as one HTML fragment.

    Args:
        versions: every version so far, oldest first.
        current: the version the learner holds now (after an undo, an earlier one); default
            the last.

    Returns:
        HTML: per group a table of feature, bar (log scale, normalised by the largest weight),
        value and the change the newest take made (against the version before that take).
    """
    if not versions:
        return '<p><i>No weights yet: record a take, then Learn.</i></p>'
    by_number = {v.version: v for v in versions}
    now = by_number.get(current, versions[-1]) if current is not None else versions[-1]
    before = _version_before_take(versions, now)
    largest = max(now.weights.values(), default=0.0)
    rows = [f'<p style="margin:0 0 4px 0">version {now.version}'
            + (f', after take <b>{html.escape(now.take)}</b>' if now.take else '')
            + (f'; change against version {before.version}' if before else '') + '</p>']
    for group, names in group_features(list(now.weights)):
        rows.append(f'<div style="font-weight:600;margin-top:6px">{html.escape(group)}</div>'
                    '<table style="width:100%;border-collapse:collapse;font-size:12px">')
        for name in names:
            w = float(now.weights[name])
            old = None if before is None else before.weights.get(name)
            width = 100.0 * bar_fraction(w, largest)
            rows.append(
                f'<tr title="{html.escape(name)}"><td style="width:38%">'
                f'{html.escape(feature_group(name)[1])}</td>'
                '<td style="width:34%"><div style="background:#e3e7ee;height:9px">'
                f'<div style="background:#2f6fde;height:9px;width:{width:.1f}%"></div>'
                f'</div></td><td style="text-align:right">{w:.2e}</td>'
                f'<td style="text-align:right;width:12%">{_change(w, old)}</td></tr>')
        rows.append('</table>')
    return ''.join(rows)


def _version_before_take(versions: Sequence[WeightVersion],
                         now: WeightVersion) -> WeightVersion | None:
    """Return the last version learned before ``now``'s take arrived (None if none)."""
    earlier = [v for v in versions if v.version < now.version]
    if not now.take:
        return earlier[-1] if earlier else None
    other = [v for v in earlier if v.take != now.take]
    return other[-1] if other else None
