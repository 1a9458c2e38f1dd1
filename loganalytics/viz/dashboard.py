"""The report dashboard: a JSON definition (``dashboards/*.json``) rendered to one offline HTML page.

A definition names the page title, each concept's label and colour, a fallback palette, and
an ordered list of panels; each panel has a ``kind`` (see :data:`loganalytics.viz.panels.PANELS`),
a ``title`` and kind-specific options (axis titles, bins, slice speeds...). It is validated
against :data:`SCHEMA`. The page embeds plotly.js once, inline, so it opens without a network.
"""

from __future__ import annotations

import dataclasses
import html
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from loganalytics import jsonfile
from loganalytics.errors import InputError

DEFINITION_FORMAT = "loganalytics.dashboard"
DEFINITION_VERSION = 1
ENV_VAR = "LOGANALYTICS_DASHBOARDS"
_AXIS = {"x_title": {"type": "string"}, "y_title": {"type": "string"}}
_NUM = {"type": "number"}

SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["format", "format_version", "panels"],
    "additionalProperties": False,
    "properties": {
        "format": {"const": DEFINITION_FORMAT},
        "format_version": {"type": "integer", "minimum": 1},
        "title": {"type": "string"},
        "concepts": {"type": "object", "additionalProperties": {
            "type": "object", "additionalProperties": False,
            "properties": {"label": {"type": "string"}, "color": {"type": "string"},
                           "dash": {"enum": ["solid", "dash", "dot", "dashdot", "longdash", "longdashdot"]}}}},
        "palette": {"type": "array", "items": {"type": "string"}, "minItems": 1},
        "panels": {"type": "array", "minItems": 1, "items": {
            "type": "object", "required": ["kind"],
            "properties": {"kind": {"type": "string"}, "title": {"type": "string"},
                           "height": {"type": "integer", "minimum": 150}}}},
    },
}
# Kind-specific options (validated per panel; unknown options are refused, so typos are loud).
PANEL_OPTIONS: dict[str, dict[str, Any]] = {
    "summary": {},
    "percentile_table": {"compare": {"type": "object", "required": ["label", "rows"], "properties": {
        "label": {"type": "string"},
        "rows": {"type": "object",
                 "additionalProperties": {"type": "array", "items": _NUM, "minItems": 6, "maxItems": 6}}}}},
    "confusion_table": {"source": {"enum": ["log", "tables"]}},
    "value_histogram": {"bins": {"type": "integer", "minimum": 2, "maximum": 2000},
                        "range": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2},
                        "log_y": {"type": "boolean"}, **_AXIS},
    "unsafe_over_time": {"bin_s": {"type": "number", "exclusiveMinimum": 0}, "layout": {"enum": ["rows", "overlay"]},
                         **_AXIS},
    "min_value_over_time": {"bin_s": {"type": "number", "exclusiveMinimum": 0}, **_AXIS},
    "table_slice": {"v_a": _NUM, "v_b": _NUM, "theta_a": _NUM, "theta_b": _NUM,
                    "resolution": {"type": "array", "items": {"type": "integer", "minimum": 5, "maximum": 1001},
                                   "minItems": 2, "maxItems": 2}, **_AXIS},
    "top_egos": {"n": {"type": "integer", "minimum": 1, "maximum": 200}, "concept": {"type": "string"}, **_AXIS},
    "breakdown": {"by": {"enum": ["lane_relation", "ego_lane", "other_lane", "log_id"]}, **_AXIS},
    "episodes": {"n": {"type": "integer", "minimum": 1, "maximum": 10000},
                 "concepts": {"type": "array", "items": {"type": "string"}, "minItems": 1}},
    "ssm_table": {"threshold_s": {"type": "number", "exclusiveMinimum": 0}},
}
_DEFAULT_PALETTE = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]
# a concept's line style follows its position, so that series that coincide (WC-HJ under HOCBF-HJ) stay apart
DASHES = ("solid", "dash", "dot", "dashdot", "longdash", "longdashdot")
WIDTHS = (3.4, 2.6, 2.0, 1.6, 1.4, 1.2)


def definitions_dir() -> Path:
    """The shipped dashboard definitions: ``$LOGANALYTICS_DASHBOARDS`` if set, else the package's
    (:mod:`loganalytics.resources`)."""
    from loganalytics import resources

    return resources.path("dashboards")


def load_definition(path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Read and validate a dashboard definition (default: ``default.json`` in :func:`definitions_dir`)."""
    import jsonschema

    path = Path(path) if path is not None else definitions_dir() / "default.json"
    if not path.exists():
        raise InputError(path, "no such dashboard definition")
    definition = jsonfile.load(path)
    if isinstance(definition, dict) and isinstance(definition.get("format_version"), int) \
            and definition["format_version"] > DEFINITION_VERSION:
        raise InputError(path, f"dashboard format version {definition['format_version']} is newer than this "
                               f"loganalytics reads ({DEFINITION_VERSION})")
    try:
        jsonschema.validate(definition, SCHEMA)
        for i, panel in enumerate(definition["panels"]):
            kind = panel["kind"]
            if kind not in PANEL_OPTIONS:
                raise InputError(path, f"panel {i + 1}: unknown kind {kind!r} (known: {', '.join(PANEL_OPTIONS)})")
            jsonschema.validate(panel, {"type": "object", "additionalProperties": False, "properties": {
                "kind": {"type": "string"}, "title": {"type": "string"}, "height": {"type": "integer"},
                **PANEL_OPTIONS[kind]}})
    except jsonschema.ValidationError as exc:
        where = "/".join(str(p) for p in exc.absolute_path) or "top level"
        raise InputError(path, f"invalid dashboard definition at {where}: {exc.message}") from None
    return definition


def concept_style(definition: Mapping[str, Any], concept: str, index: int) -> dict[str, Any]:
    """``{"label", "color", "dash", "width"}`` of a concept: from the definition, else its name, the palette
    and the concept's position (dash pattern and line width, widest first)."""
    palette = definition.get("palette") or _DEFAULT_PALETTE
    style = dict(definition.get("concepts", {}).get(concept, {}))
    style.setdefault("label", concept)
    style.setdefault("color", palette[index % len(palette)])
    style.setdefault("dash", DASHES[index % len(DASHES)])
    style.setdefault("width", WIDTHS[min(index, len(WIDTHS) - 1)])
    return style


@dataclasses.dataclass(frozen=True)
class Context:
    """Everything a panel may draw from: the scored rows, their metadata, the tables and report tables."""

    scored: pl.DataFrame
    meta: Mapping[str, Any]
    tables: Mapping[str, Any]
    percentiles: pl.DataFrame
    log_confusion: pl.DataFrame
    table_confusion: pl.DataFrame
    definition: Mapping[str, Any]
    reference: str = "wc-hj"
    events: pl.DataFrame | None = None  # loganalytics.events.events(scored); computed from ``scored`` when None
    ssm: pl.DataFrame | None = None  # loganalytics.ssm.ssm_percentiles(scored); from ``scored`` when None

    @property
    def concepts(self) -> list[str]:
        return list(self.meta["concepts"])

    def style(self, concept: str) -> dict[str, Any]:
        return concept_style(self.definition, concept, self.concepts.index(concept) if concept in self.concepts else 0)

    def episodes(self) -> pl.DataFrame:
        """The unsafe episodes (``events`` if given, else from the scored rows)."""
        if self.events is not None:
            return self.events
        from loganalytics.events import events

        return events(self.scored, self.concepts)


@dataclasses.dataclass(frozen=True)
class Panel:
    """One rendered panel: a plotly figure or an HTML fragment (tables), with its definition."""

    spec: Mapping[str, Any]
    figure: Any = None
    html: str | None = None


def build_figures(ctx: Context) -> list[Panel]:
    """Render every panel of the definition, in order."""
    from loganalytics.viz import panels

    out = []
    for spec in ctx.definition["panels"]:
        result = panels.PANELS[spec["kind"]](ctx, spec)
        if isinstance(result, str):
            out.append(Panel(spec, html=result))
        else:
            result.update_layout(title=result.layout.title.text or spec.get("title"), template="plotly_white",
                                 height=spec.get("height", result.layout.height or 460),
                                 margin=dict(l=70, r=30, t=60, b=60))
            out.append(Panel(spec, figure=result))
    return out


_CSS = """body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px auto;max-width:1200px;
color:#222}
h1{font-size:1.6em}h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ddd;padding-bottom:4px}
table.la{border-collapse:collapse;font-size:.9em;margin:8px 0}
table.la td,table.la th{border:1px solid #ccc;padding:3px 8px;text-align:right}
table.la th{background:#f4f4f4}table.la td:first-child,table.la th:first-child{text-align:left}
.note{color:#666;font-size:.85em}.swatch{display:inline-block;width:.8em;height:.8em;margin-right:.35em;border-radius:2px}
table.sortable{font-size:.82em}table.sortable th{cursor:pointer}table.sortable td{white-space:nowrap}
table.sortable th:after{content:" \\2195";color:#aaa}.scroll{max-height:520px;overflow:auto}"""
# click a header of a ``sortable`` table to sort by that column (numbers numerically; again to reverse)
_SORT_JS = """document.querySelectorAll('table.sortable').forEach(function(t){
t.querySelectorAll('th').forEach(function(h,i){
h.addEventListener('click',function(){var rows=Array.from(t.querySelectorAll('tr')).slice(1);
var asc=h.dataset.asc!=='1';
h.dataset.asc=asc?'1':'0';
function key(r){var c=r.children[i];var v=c.dataset.sort!==undefined?c.dataset.sort:c.textContent;
var n=parseFloat(v.replace(/,/g,''));return isNaN(n)?v:n;}rows.sort(function(a,b){var x=key(a),y=key(b);
return (x<y?-1:x>y?1:0)*(asc?1:-1);});rows.forEach(function(r){t.appendChild(r);});});});});"""


def render_html(ctx: Context, rendered: list[Panel]) -> str:
    """One self-contained page: inline plotly.js, then each panel (deterministic element ids)."""
    import plotly.io as pio
    import plotly.offline

    title = html.escape(ctx.definition.get("title", "loganalytics report"))
    body = [f"<h1>{title}</h1>"]
    for i, panel in enumerate(rendered):
        kind = panel.spec["kind"]
        if panel.figure is not None:
            div = pio.to_html(panel.figure, full_html=False, include_plotlyjs=False, div_id=f"panel-{i:02d}-{kind}",
                              config={"displaylogo": False, "responsive": True})
            body.append(f'<section id="s{i:02d}">{div}</section>')
        else:
            heading = html.escape(panel.spec.get("title", kind))
            body.append(f'<section id="s{i:02d}"><h2>{heading}</h2>{panel.html}</section>')
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{title}</title><style>{_CSS}</style>"
            f"<script type=\"text/javascript\">{plotly.offline.get_plotlyjs()}</script></head>\n<body>\n"
            + "\n".join(body) + f"\n<script>{_SORT_JS}</script>\n</body></html>\n")


def export_png(rendered: list[Panel], directory: Path) -> str | None:
    """Write each figure panel as ``NN_<kind>.png``; returns why not, or None when done."""
    try:
        import kaleido  # noqa: F401
    except ImportError:
        return "kaleido is not installed (pip install 'loganalytics[export]'; it also needs a Chromium)"
    directory.mkdir(parents=True, exist_ok=True)
    for i, panel in enumerate(rendered):
        if panel.figure is None:
            continue
        try:
            panel.figure.write_image(directory / f"{i:02d}_{panel.spec['kind']}.png")
        except Exception as exc:  # kaleido raises its own types when no Chromium can start
            for stale in directory.glob("*.png"):
                stale.unlink()
            return f"kaleido could not render ({type(exc).__name__}: {' '.join(str(exc).split())[:120]}); " \
                   "it needs a Chromium (see kaleido.get_chrome)"
    return None
