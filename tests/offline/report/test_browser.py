"""The report in a real browser (issue 24): Debian's Chromium, headless, driven by selenium
through Debian's chromedriver (the W3C WebDriver reference client; it reads the browser's
console log and runs script in the page, and with the distribution's driver nothing is
downloaded). For the index.html of a not-certified and a certified certificate, at a
1280x900 viewport: no console error, every ``<img>`` decoded (``naturalWidth > 0``), the
verdict and the first root cause (certified: the eta line) inside the first screen. The
same checks run on deliberately broken pages -- a broken image, a console error, the root
cause pushed below the first screen -- and must fail there.

Skipped, with the reason, where ``/usr/bin/chromium`` or ``/usr/bin/chromedriver`` is missing
(``.ci/run`` installs both with apt-get)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.offline.report import render_report
from tests.paths import ROOT

CHROMIUM, DRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync")
WIDTH, HEIGHT = 1280, 900

pytestmark = pytest.mark.skipif(
    not (CHROMIUM.exists() and DRIVER.exists()),
    reason="Debian chromium and chromium-driver are not installed (.ci/run installs them: "
           "apt-get install -y chromium chromium-driver)")

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is in the test extra")


@pytest.fixture(scope="module")
def browser():  # noqa: ANN201
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="stmpc-verify-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for f in FLAGS:
        opts.add_argument(f)
    opts.add_argument(f"--user-data-dir={profile}")
    opts.add_argument(f"--window-size={WIDTH},{HEIGHT}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(str(DRIVER)), options=opts)
    drv.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                        {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1,
                         "mobile": False})
    yield drv
    drv.quit()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def pages(tmp_path_factory):  # noqa: ANN001,ANN201
    out = tmp_path_factory.mktemp("browser")
    return {n: render_report(load_certificate(ROOT / "certificates" / f"{n}.json"), out / n)
            / "index.html" for n in ("paper-case1", "paper-case1-reach")}


_STATE = """
const vis = (el) => { if (!el) return null; const b = el.getBoundingClientRect();
  return {top: b.top, bottom: b.bottom, text: el.innerText.slice(0, 200)}; };
return {height: window.innerHeight, width: window.innerWidth,
        images: [...document.images].map(i => ({alt: i.alt, complete: i.complete,
                                                  w: i.naturalWidth})),
        verdict: vis(document.querySelector('.verdict')),
        root: vis(document.querySelector('ul.roots > li.root')),
        eta: vis(document.querySelector('.verdict + p'))};
"""


def problems(drv, page: Path, expect_root: str | None) -> list[str]:  # noqa: ANN001
    """What is wrong with ``page`` in the browser (empty: nothing)."""
    drv.get_log("browser")   # drop what an earlier page logged
    drv.get(page.as_uri())
    s = drv.execute_script(_STATE)
    out = [f"console: {e['message']}" for e in drv.get_log("browser") if e["level"] == "SEVERE"]
    assert (s["width"], s["height"]) == (WIDTH, HEIGHT)
    if not s["images"]:
        out.append("no <img> on the page")
    out += [f"image not decoded: {i['alt'][:60]}" for i in s["images"]
            if not (i["complete"] and i["w"] > 0)]
    for key, what in (("verdict", "the verdict"),
                      ("root" if expect_root else "eta", expect_root or "the eta line")):
        box = s[key]
        if box is None:
            out.append(f"{what}: not on the page")
        elif not (0 <= box["top"] and box["top"] + 20 <= s["height"]):
            out.append(f"{what}: not in the first {WIDTH}x{HEIGHT} screen (top {box['top']})")
        elif key == "root" and expect_root not in box["text"]:
            out.append(f"first root cause is not {expect_root}: {box['text'][:80]}")
    return out


def test_not_certified_report_in_the_browser(browser, pages) -> None:  # noqa: ANN001
    assert problems(browser, pages["paper-case1"], "trigger.grid") == []


def test_certified_report_in_the_browser(browser, pages) -> None:  # noqa: ANN001
    page = pages["paper-case1-reach"]
    assert problems(browser, page, None) == []
    assert "0.001014" in browser.find_element("css selector", ".verdict + p").text


@pytest.mark.parametrize("breakage, expected", [
    ('<img alt="broken figure" src="data:image/png;base64,iVBORw0KGgoAAAA">',
     "image not decoded: broken figure"),
    ('<script>console.error("stmpc-verify test: deliberate error")</script>', "console: "),
    ('<div style="height: 1200px"></div>', "trigger.grid: not in the first 1280x900 screen"),
], ids=["broken image", "console error", "root below the first screen"])
def test_broken_pages_fail_the_checks(browser, pages, tmp_path, breakage: str,
                                      expected: str) -> None:  # noqa: ANN001
    """Broken variants: each breakage, inserted before 'Why not certified', is reported."""
    src = pages["paper-case1"]
    html = src.read_text(encoding="utf-8").replace("<h2>Why not certified</h2>",
                                                   breakage + "<h2>Why not certified</h2>", 1)
    broken = src.parent / "broken.html"
    broken.write_text(html, encoding="utf-8")
    found = problems(browser, broken, "trigger.grid")
    assert any(expected in p for p in found), found
