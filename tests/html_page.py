"""The parts of a gantryctl HTML report the tests check, parsed with the standard library."""

import json
from html.parser import HTMLParser


class Page(HTMLParser):
    """Images (``<img>`` attributes), tables (by id, rows of cell texts; ``tableN`` for a
    table without an id), JSON scripts (by id) and notes (``<p class="note">``) of a page.

    Parameters
    ----------
    text : str, optional
        The HTML; more can be given with :meth:`feed`.
    """

    def __init__(self, text=None):
        super().__init__()
        self.images, self.tables, self.scripts, self.notes = [], {}, {}, []
        self._table = self._row = self._cell = self._script = self._note = None
        if text is not None:
            self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a)
        elif tag == "table":
            self._table = (a.get("id") or f"table{len(self.tables)}", [])
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "script" and a.get("type") == "application/json":
            self._script = (a.get("id"), [])
        elif tag == "p" and a.get("class") == "note":
            self._note = []

    def handle_data(self, data):
        for buf in (self._cell, self._note):
            if buf is not None:
                buf.append(data)
        if self._script is not None:
            self._script[1].append(data)

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self._table[1].append(self._row)
            self._row = None
        elif tag == "table" and self._table is not None:
            self.tables[self._table[0]] = self._table[1]
            self._table = None
        elif tag == "script" and self._script is not None:
            self.scripts[self._script[0]] = json.loads("".join(self._script[1]))
            self._script = None
        elif tag == "p" and self._note is not None:
            self.notes.append("".join(self._note))
            self._note = None
