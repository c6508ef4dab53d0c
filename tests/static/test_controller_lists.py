"""The panel's controller lists (static/index.html, static/tuning.js) name exactly the API's controllers."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

from app.schemas.gains import CONTROLLER_NAMES

STATIC = Path(__file__).resolve().parents[2] / "static"


class _Selects(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.options: dict[str, list[str]] = {}
        self._select: str | None = None
        self._in_option = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        named = dict(attrs)
        if tag == "select":
            self._select = named.get("data-testid") or named.get("id") or named.get("name") or "?"
            self.options.setdefault(self._select, [])
        elif tag == "option" and self._select is not None:
            self._in_option = True

    def handle_endtag(self, tag: str) -> None:
        if tag == "select":
            self._select = None
        elif tag == "option":
            self._in_option = False

    def handle_data(self, data: str) -> None:
        if self._in_option and self._select is not None and data.strip():
            self.options[self._select].append(data.strip())


def test_every_controller_select_of_the_panel_offers_every_controller() -> None:
    parser = _Selects()
    parser.feed((STATIC / "index.html").read_text())
    lists = {name: opts for name, opts in parser.options.items() if "ff+pid" in opts}
    assert len(lists) >= 3, lists  # the run form, the live switch, the history filter
    for name, options in lists.items():
        assert set(options) - {"any"} == set(CONTROLLER_NAMES), name


def test_the_tuning_view_has_ranges_and_a_choice_for_every_controller() -> None:
    text = (STATIC / "tuning.js").read_text()
    defaults = text[text.index("GAIN_DEFAULTS") : text.index("};", text.index("GAIN_DEFAULTS"))]
    named = set(re.findall(r'(?:"([a-z+]+)"|\b([a-z]+)): \[\[', defaults))
    assert {a or b for a, b in named} == set(CONTROLLER_NAMES)
    choice = re.search(r"<select name=\"controller\"[^>]*>(.*?)</select>", text, re.S)
    assert choice is not None
    assert set(re.findall(r"<option>([^<]+)</option>", choice.group(1))) == set(CONTROLLER_NAMES)
