"""The tune page in a real browser: Debian's chromium driven by Playwright (no browser download).

The server runs in-process on a free port over the oracle-annotated sample log, so typing a class
name of the sample scene must make the masks cover that class's ground-truth pixels. A missing
chromium or Playwright fails these tests (with the reason); it is never a silent skip.

Every wait is on the page's state (``window.tuneStats``, the DOM), never on time: a busy machine
makes the page slower, not different. The timeout is long because it only matters on failure.
"""

from __future__ import annotations

import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest

from otas_logs.config.classes import load_classes
from otas_logs.sample.scene import SKY, TREE
from otas_logs.tune.server import TuneServer, create_app
from otas_logs.tune.session import TuneSession

CHROMIUM = "/usr/bin/chromium"
READ_MASK = """(i) => {
  const img = document.querySelectorAll('#grid .mask')[i];
  const canvas = document.createElement('canvas');
  canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
  const ctx = canvas.getContext('2d');
  ctx.drawImage(img, 0, 0);
  const data = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
  let bits = '';
  for (let k = 3; k < data.length; k += 4) bits += data[k] > 0 ? '1' : '0';
  return [canvas.height, canvas.width, bits];
}"""
SHOWS = "(word) => window.tuneStats.state !== null && window.tuneStats.state.includes(JSON.stringify(word))"
# the masks shown are those of the slider's current value, answered after update n
SHOWS_THRESHOLD = """(n) => window.tuneStats.updates > n && window.tuneStats.state !== null
  && JSON.parse(window.tuneStats.state).classes[0].threshold
     === Number(document.querySelector('.threshold').value)"""
WAIT_MS = 120_000


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as err:
        pytest.fail(f"playwright is not installed ({err}); the tune page's browser tests need it")
    path = shutil.which("chromium") or CHROMIUM
    if not Path(path).exists():
        pytest.fail("chromium is not installed (apt-get install chromium); the tune page's tests need it")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=path, args=["--no-sandbox"], headless=True)
        yield browser
        browser.close()


def _serve(session, out, **kwargs):
    return TuneServer(create_app(session, out=out, **kwargs)).start()


def _open(browser, server):
    """A new page on the server's (tokened) URL, once the page has loaded its sample."""
    page = browser.new_page()
    page.set_default_timeout(WAIT_MS)
    page.goto(server.url)
    page.wait_for_selector("body[data-ready='1']")
    return page


@pytest.fixture
def page(browser, session, tmp_path):
    server = _serve(session, tmp_path / "chosen.classes.toml")
    page = _open(browser, server)
    yield page
    page.close()
    server.stop()


def _masks(page, count):
    out = []
    for i in range(count):
        height, width, bits = page.evaluate(READ_MASK, i)
        out.append(np.frombuffer(bits.encode(), np.uint8).reshape(height, width) == ord("1"))
    return np.stack(out)


def _iou(a, b):
    return np.logical_and(a, b).sum() / np.logical_or(a, b).sum()


def test_typing_a_prompt_makes_the_masks_cover_its_pixels(page, session, oracle_annotated):
    bag = oracle_annotated[1]
    truth = np.stack([bag.semantic[f.stamp_ns] for f in session.frames])
    prompts = page.locator(".class .prompts").first
    prompts.press_sequentially("tree", delay=40)
    page.wait_for_function(SHOWS, arg="tree")
    tree = _masks(page, len(session.frames))
    assert tree.shape == truth.shape
    assert _iou(tree, truth == TREE) >= 0.5, _iou(tree, truth == TREE)
    coverage = page.locator(".class .coverage").first.inner_text()
    assert coverage.endswith("%") and float(coverage[:-1]) == pytest.approx(100 * tree.mean(), abs=0.1)
    prompts.fill("sky")
    page.wait_for_function(SHOWS, arg="sky")
    sky = _masks(page, len(session.frames))
    assert _iou(sky, truth == SKY) >= 0.75 and sky[:, :10].mean() > 0.9 > sky[:, -10:].mean()
    assert not np.array_equal(sky, tree)


def test_keystroke_to_masks_latency(page, session):
    """Not a speed test (the CI machine is shared): records the timings the page measures."""
    page.locator(".class .prompts").first.fill("road")
    page.wait_for_function(SHOWS, arg="road")
    server, e2e = [], []
    for threshold in (0.3, 0.4, 0.6, 0.7, 0.5):
        before = page.evaluate("window.tuneStats.updates")
        page.evaluate(
            "(v) => { const s = document.querySelector('.threshold'); s.value = v;"
            " s.dispatchEvent(new Event('input', {bubbles: true})); }",
            threshold,
        )
        page.wait_for_function(SHOWS_THRESHOLD, arg=before)
        stats = page.evaluate("window.tuneStats")
        server.append(stats["serverMs"] + stats["encodeMs"])
        e2e.append(stats["e2eMs"])
    print(
        f"{len(session.frames)} frames: server median {statistics.median(server):.1f} ms, "
        f"keystroke to masks median {statistics.median(e2e):.1f} ms (60 ms debounce included)"
    )
    assert all(t > 0 for t in e2e)


def test_classes_are_saved_as_a_classes_file(page, tmp_path):
    page.locator(".class .name").first.fill("trees")
    page.locator(".class .prompts").first.fill("tree")
    page.locator("#negatives").fill("grass, sky")
    page.click("#add-class")
    page.locator(".class .prompts").nth(1).fill("water")
    page.wait_for_function(SHOWS, arg="water")
    page.click("#save")
    page.wait_for_function("document.getElementById('save-status').textContent.startsWith('saved')")
    named = load_classes(tmp_path / "chosen.classes.toml")
    assert [(c.name, c.prompts) for c in named.classes] == [("trees", ("tree",)), ("water", ("water",))]
    assert named.negatives == ("grass", "sky") and named.classes[0].threshold == 0.5
    page.locator(".class .name").first.fill("woods")
    page.evaluate("document.getElementById('save-status').textContent = ''")  # the first save's
    page.click("#save")  # again: this page's own file is replaced
    page.wait_for_function("document.getElementById('save-status').textContent.includes('saved 2')")
    assert [c.name for c in load_classes(tmp_path / "chosen.classes.toml").classes] == ["woods", "water"]


def test_the_refinement_toggle_says_why_it_is_off(page):
    assert page.locator("#refine").is_disabled()
    assert page.locator("#refine-note").inner_text() == "unavailable: the preset names no refiner"


def test_refinement_on_the_selected_frame(browser, session, tmp_path):
    from tests.tune.test_session import _HalfRefiner

    refining = TuneSession(session.frames, session.preset, session._text, refiner=_HalfRefiner)
    server = _serve(refining, tmp_path / "x.toml")
    page = _open(browser, server)
    try:
        page.locator("#grid .frame").nth(3).click()
        page.wait_for_function("document.querySelectorAll('#grid .frame')[3].classList.contains('active')")
        page.locator(".class .prompts").first.fill("sky")
        page.wait_for_function(SHOWS, arg="sky")
        plain = _masks(page, len(session.frames))
        page.check("#refine")
        # the answer to the refining request, not any update that was still on its way
        page.wait_for_function(f"(word) => window.tuneStats.refined === 3 && ({SHOWS})(word)", arg="sky")
        refined = _masks(page, len(session.frames))
        assert not refined[3][:, refined.shape[2] // 2 :].any() and plain[3][:, plain.shape[2] // 2 :].any()
        assert np.array_equal(np.delete(plain, 3, 0), np.delete(refined, 3, 0))
    finally:
        page.close()
        server.stop()


def test_the_page_shows_the_random_weights_warning_only_when_given(browser, session, tmp_path):
    """Masks from random weights are not results: the page says so in a banner, as the CLI does."""
    for warning in ("RANDOM WEIGHTS: not results", ""):
        server = _serve(session, tmp_path / "w.toml", warning=warning)
        page = _open(browser, server)
        try:
            banner = page.locator("#warning")
            assert banner.is_visible() == bool(warning)
            assert banner.inner_text() == warning
        finally:
            page.close()
            server.stop()


def test_the_page_needs_the_printed_url_and_its_token(browser, session, tmp_path):
    """Without the token the index is a 403 saying where to go; with it every request the page
    makes (API calls, frame images) carries it: the page loads and saves."""
    server = _serve(session, tmp_path / "t.toml")
    page = browser.new_page()
    page.set_default_timeout(WAIT_MS)
    try:
        refused = page.goto(server.url.split("?")[0])
        assert refused.status == 403 and "open the URL that otas-logs tune printed" in page.inner_text("body")
        page.goto(server.url)
        page.wait_for_selector("body[data-ready='1']")
        frames = "[...document.querySelectorAll('#grid .frame img:not(.mask)')]"
        page.wait_for_function(f"{frames}.every((img) => img.naturalWidth > 0)")  # loaded with the token
        page.locator(".class .prompts").first.fill("sky")
        page.wait_for_function(SHOWS, arg="sky")
        page.click("#save")
        page.wait_for_function("document.getElementById('save-status').textContent.startsWith('saved 1')")
        assert [c.name for c in load_classes(tmp_path / "t.toml").classes] == ["sky"]
    finally:
        page.close()
        server.stop()


def test_the_page_opens_with_the_classes_the_log_was_annotated_with(browser, session, tmp_path):
    from otas_logs.stages.prompting import PromptClass, PromptSet
    from otas_logs.tune.state import state_from_provenance

    road = PromptClass("road", ("road", "gravel"), ("sky", "grass"), 0.42, (200, 10, 10))
    tree = PromptClass("woods", ("tree",), ("sky", "grass", "rock"), 0.6, (10, 150, 10))
    initial = state_from_provenance(PromptSet((road, tree), multi_class=True).to_dict())
    server = _serve(session, tmp_path / "c.toml", initial=initial)
    page = _open(browser, server)
    try:
        assert page.locator("#negatives").input_value() == "sky, grass"
        rows = page.locator(".class")
        assert rows.count() == 2
        assert rows.nth(0).locator(".name").input_value() == "road"
        assert rows.nth(0).locator(".prompts").input_value() == "road, gravel"
        assert rows.nth(1).locator(".class-negatives").input_value() == "rock"
        assert rows.nth(0).locator(".color").input_value() == "#c80a0a"
        assert float(rows.nth(1).locator(".threshold").input_value()) == pytest.approx(0.6)
        page.wait_for_function(SHOWS, arg="tree")  # the masks of those classes, without typing
    finally:
        page.close()
        server.stop()
