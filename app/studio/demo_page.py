"""A recording as one self-contained .html: the project's page (static/demo.html) around viser's player.

viser's client build is a single index.html with its scripts, styles and its default environment map inlined;
`StateSerializer.as_html` injects the scene into it as `window.__VISER_EMBED_DATA__`. It serializes the
recording itself, and a serializer serializes once, so this module injects the bytes of the one
`serialize()` the `.viser` file also gets, the way `as_html` does (viser 1.1.1, `viser/infra/_infra.py`).
The player runs in an iframe's `srcdoc`, so its document stays viser's own and the page around it is ours.
Nothing is fetched: no fonts (system fonts), no CDN, no HDRI (the scene sends no environment map message and
the client's default one is built in); tests/test_record.py and the browser test check it.
"""

from __future__ import annotations

import base64
import html
import string
from dataclasses import dataclass, field
from pathlib import Path

import viser

import prism_loc
from app.studio.layer_menu import LegendRow, legend_html
from prism_loc.errors import UserError

STATIC = Path(__file__).resolve().parents[2] / "static"
TEMPLATE = STATIC / "demo.html"
VISER_CLIENT = Path(viser.__file__).parent / "client" / "build" / "index.html"


@dataclass(frozen=True)
class DemoInfo:
    """What the page says about the recording."""

    title: str
    summary: str  # one paragraph: what the recording shows (log, map, backend, span, speed)
    backend: str = ""
    params: list[tuple[str, str]] = field(default_factory=list)  # (name, value) rows of the table
    command: str = ""
    notes: list[str] = field(default_factory=list)  # extra lines: what was decimated, and how
    # the legend of the layers the recording drew (`layer_menu.legend_rows`): its backend's, not laser2d's
    legend: list[LegendRow] = field(default_factory=list)


def player_html(scene: bytes, dark_mode: bool = False) -> str:
    """viser's client with `scene` (a `.viser` file's bytes) embedded, as `StateSerializer.as_html` builds it."""
    client = VISER_CLIENT.read_text(encoding="utf-8")
    inject = (
        "<script>"
        f'window.__VISER_EMBED_DATA__="{base64.b64encode(scene).decode("ascii")}";'
        f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};"
        "</script>"
    )
    head_end = client.index("</head>")
    return client[:head_end] + inject + client[head_end:]


def template_text(template: Path = TEMPLATE) -> str:
    """static/demo.html, or a UserError saying why it is missing: static/ sits beside the packages in a checkout,
    not inside them, so a wheel does not carry it (`record` checks this before it replays)."""
    if not template.is_file():
        raise UserError(
            f"the recording page's template {template} is missing: record and the studio's Record button run from "
            "a checkout of prism_loc installed with `pip install -e .` (README), not from a wheel"
        )
    return template.read_text(encoding="utf-8")


def demo_html(scene: bytes, info: DemoInfo) -> str:
    """The standalone page: title, what it shows, the player, the parameters as a table, the command."""
    rows = "\n".join(
        f'          <tr><td>{html.escape(name)}</td><td class="value">{html.escape(value)}</td></tr>'
        for name, value in info.params
    )
    notes = "".join(f"<p>{html.escape(line)}</p>" for line in info.notes)
    return string.Template(template_text()).substitute(
        title=html.escape(info.title),
        summary=html.escape(info.summary),
        player=html.escape(player_html(scene), quote=True),
        backend=html.escape(info.backend or "backend"),
        rows=rows or '          <tr><td colspan="2">(none)</td></tr>',
        command=html.escape(info.command),
        notes=notes,
        legend=legend_html(info.legend) or "<li>(nothing was drawn)</li>",
        version=html.escape(str(getattr(prism_loc, "__version__", ""))),
        viser_version=html.escape(viser.__version__),
    )


def params_rows(params: object) -> list[tuple[str, str]]:
    """(name, value) of every declared parameter, in declaration order, with its unit."""
    from prism_loc import params as P

    if params is None:
        return []
    rows = []
    for item in P.spec(params):
        value = getattr(params, item.name)
        text = f"{value:g}" if isinstance(value, float) else str(value)
        rows.append((item.name, f"{text} {item.unit}".rstrip()))
    return rows
