"""Reading an HTML report back, for the report tests (test_report, test_check_report): an HTML
parser (links, images, the index's rows), `broken_references`, and a real browser (Chromium,
headless: screenshots and a harness page that loads every page and image)."""

import html.parser
import json
import os
import shutil
import subprocess
from pathlib import Path
from urllib.parse import urlsplit

import matplotlib.image
import numpy as np
import pytest


class Page(html.parser.HTMLParser):
    """Links, images, scripts and the index's table rows (cells with their data-sort)."""

    def __init__(self):
        super().__init__()
        self.hrefs, self.srcs, self.stylesheets, self.scripts = [], [], [], []
        self.rows: list[list[tuple[str, str | None]]] = []
        self._cell: list[str] | None = None
        self._sort: str | None = None
        self._in_body = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "href" in a:
            (self.stylesheets if tag == "link" else self.hrefs).append(a["href"])
        if "src" in a:
            (self.scripts if tag == "script" else self.srcs).append(a["src"])
        if tag == "tbody":
            self._in_body = True
        elif tag == "tr" and self._in_body:
            self.rows.append([])
        elif tag == "td" and self._in_body:
            self._cell, self._sort = [], a.get("data-sort")

    def handle_endtag(self, tag):
        if tag == "tbody":
            self._in_body = False
        elif tag == "td" and self._cell is not None:
            self.rows[-1].append(("".join(self._cell).strip(), self._sort))
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def parse_page(path: Path) -> Page:
    page = Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def broken_references(root: Path) -> list[str]:
    """Every href/src of every page that is external or does not resolve to a file under
    `root`; every image that is not a decodable, non-blank PNG or SVG."""
    problems = []
    for page_path in sorted(root.rglob("*.html")):
        page = parse_page(page_path)
        if page.stylesheets or page.scripts:
            problems.append(f"{page_path}: external stylesheet or script")
        for ref in page.hrefs + page.srcs:
            parts = urlsplit(ref)
            if parts.scheme or parts.netloc or ref.startswith("/"):
                problems.append(f"{page_path}: {ref}: not a relative link")
                continue
            target = (page_path.parent / parts.path).resolve()
            if not target.is_file() or root.resolve() not in target.parents:
                problems.append(f"{page_path}: {ref}: no such file in the report")
        for src in page.srcs:
            target = page_path.parent / src
            if target.is_file() and not is_picture(target):
                problems.append(f"{page_path}: {src}: not a non-blank PNG or SVG")
    return problems


def is_picture(path: Path) -> bool:
    data = path.read_bytes()
    if path.suffix == ".svg":
        return b"<svg" in data[:500]
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return False
    try:
        pixels = matplotlib.image.imread(path)
    except Exception:  # a truncated or corrupt file: PIL raises several kinds
        return False
    return drawn_fraction(pixels) > 0.01


def drawn_fraction(pixels: np.ndarray) -> float:
    """The fraction of pixels that differ from the top-left one (the background)."""
    rgb = pixels[..., :3]
    return float(np.mean(np.any(rgb != rgb[0, 0], axis=-1)))


# Loads the index and every page it links to (XHR: --allow-file-access-from-files), then every
# image of every page as the browser decodes it, and writes what it found into the page.
HARNESS = """<!DOCTYPE html><html><body><pre id="out">pending</pre><script>
function get(url) {
  return new Promise(function (ok, fail) {
    var x = new XMLHttpRequest();
    x.open("GET", url);
    x.onload = function () { ok(x.responseText); };
    x.onerror = function () { fail(new Error("cannot load " + url)); };
    x.send();
  });
}
function image(url) {
  return new Promise(function (ok) {
    var i = new Image();
    i.onload = function () { ok([url, i.naturalWidth]); };
    i.onerror = function () { ok([url, 0]); };
    i.src = url;
  });
}
async function main() {
  var index = INDEX, out = {pages: [], images: [], errors: []}, pages = [index];
  var doc = new DOMParser().parseFromString(await get(index), "text/html");
  doc.querySelectorAll("a[href]").forEach(function (a) {
    pages.push(new URL(a.getAttribute("href"), index).href);
  });
  for (var p of pages) {
    var text;
    try { text = await get(p); } catch (e) { out.errors.push(String(e)); continue; }
    out.pages.push(p);
    var d = new DOMParser().parseFromString(text, "text/html");
    for (var img of d.querySelectorAll("img")) {
      out.images.push(await image(new URL(img.getAttribute("src"), p).href));
    }
  }
  document.getElementById("out").textContent = JSON.stringify(out);
}
main().catch(function (e) { document.getElementById("out").textContent = "ERROR " + e; });
</script></body></html>
"""


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail("chromium is not installed: .ci/run installs the Debian package")
    pytest.skip("chromium is not installed (in CI, where CI=true, this test fails instead)")


def run_chromium(*args: str) -> str:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"]
    done = subprocess.run(
        [chromium(), *flags, *args], capture_output=True, text=True, timeout=120, check=True
    )
    return done.stdout


def screenshot(page: Path, png: Path, size: str) -> np.ndarray:
    run_chromium(f"--screenshot={png}", f"--window-size={size}", page.as_uri())
    return matplotlib.image.imread(png)


def browser_harness(index: Path, harness: Path) -> dict:
    """What the browser found from `index` (HARNESS written to `harness`): the pages it
    visited, each image with its decoded width, and the load errors."""
    harness.write_text(HARNESS.replace("INDEX", json.dumps(index.as_uri())))
    dom = run_chromium(
        "--allow-file-access-from-files",
        "--virtual-time-budget=30000",
        "--dump-dom",
        harness.as_uri(),
    )
    return json.loads(html.unescape(dom.split('<pre id="out">')[1].split("</pre>")[0]))
