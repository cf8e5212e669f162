"""The browser demo end to end: real headless Chromium (Debian's /usr/bin/chromium, driven by
Playwright) loads the page, switches the mode and the nodding and moves the target through the
GUI (the Target number fields: dragging the gizmo in a WebGL canvas is impractical headless),
and the server side checks that the running controller saw every change. A screenshot goes to
test-artifacts/web_e2e.png. Only 127.0.0.1 is contacted."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from tests.browser import ARGS, CHROMIUM, wait_for

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(),
                                reason="/usr/bin/chromium is missing (.ci/system-deps.sh "
                                       "installs Debian's chromium)")



@pytest.fixture(scope="module")
def demo():
    from web import app as web_app

    d = web_app.Demo(web_app.DEFAULT_TASKS, host="127.0.0.1", port=0)
    yield d
    d.stop()


@pytest.fixture(scope="module")
def page(demo):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 800})
        # Software WebGL (llvmpipe) on a loaded two-core machine can keep the page's main thread
        # busy for tens of seconds: a click that waits is slow, not wrong (CI failed at 30 s).
        pg.set_default_timeout(120000)
        pg.route("**/*", lambda route: route.continue_()
                 if route.request.url.startswith(("http://127.0.0.1", "ws://127.0.0.1"))
                 else route.abort())
        pg.goto(demo.url, wait_until="domcontentloaded")
        yield pg
        browser.close()


def select(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def row_inputs(page, label: str):
    return page.locator(f"xpath=//label[text()='{label}']"
                        "/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input")


def test_page_loads_and_drives_the_loop(demo, page):
    # the scene and the GUI are up, and the browser is a connected client
    page.locator("canvas").first.wait_for(state="visible", timeout=30000)
    page.get_by_text("RTF").first.wait_for(timeout=30000)
    wait_for(lambda: len(demo.server.get_clients()) >= 1, what="a connected client")
    wait_for(lambda: demo.session.stats.camera_fps() > 1.0, what="camera frames")

    # mode: qp → pinv through the drop-down
    assert demo.session.system.controller.name == "qp"
    select(page, "Mode", "pinv")
    wait_for(lambda: demo.session.system.controller.name == "pinv", what="the pinv controller")
    k = demo.session.loop.k
    wait_for(lambda: demo.session.loop.k > k + 20, what="ticks on pinv")
    assert demo.session.loop.log.status[-1] == "solved"

    # nodding: amplitude 0.2 rad, then mode secondary; the neck pitch swings
    nod = demo.session.system.tasks.nodding
    amp = row_inputs(page, "Amplitude [rad]").last
    amp.fill("0.2")
    amp.press("Enter")
    wait_for(lambda: abs(nod.amplitude_rad - 0.2) < 1e-9, what="nodding amplitude 0.2")
    select(page, "Nodding", "secondary")
    wait_for(lambda: nod.mode == "secondary", what="nodding secondary")
    i = demo.session.system.model.index(nod.joint)
    wait_for(lambda: abs(demo.session.loop.q[i]) > 0.1, timeout=10, what="the neck pitch nodding")

    # target: z = 1.7 m through the Target fields; the controller gets the new r
    z = row_inputs(page, "Target").nth(2)
    z.fill("1.7")
    z.press("Enter")
    wait_for(lambda: abs(demo.session.system.scenario.position_m[2] - 1.7) < 1e-9, what="target z")
    wait_for(lambda: demo.session.loop.log.r and abs(demo.session.loop.log.r[-1][2] - 1.7) < 1e-9,
             what="the loop's target at z = 1.7")
    wait_for(lambda: max(demo.session.narrow_errors(demo.session.snapshot.uv)) < 3.0, timeout=10,
             what="the new target in the image centre")
    np.testing.assert_allclose(demo.scene.gizmo.position[2], 1.7)

    # the server-side gizmo drag (what the canvas drag calls) shows up in the GUI fields;
    # first let the edited field lose focus, so a late change event from it cannot race the drag
    z.blur()
    page.wait_for_timeout(500)
    demo.session.drag_target([1.1, -0.2, 1.55])
    wait_for(lambda: abs(float(row_inputs(page, "Target").nth(1).input_value()) + 0.2) < 1e-6,
             what="the GUI showing the dragged target")

    # the moving base: the VOR switch acts on the running loop, the walking base restarts it
    page.get_by_label("VOR", exact=True).check()
    wait_for(lambda: demo.session.system.tasks.vor.enabled, what="the VOR on")
    page.get_by_label("Walking base", exact=True).check()
    wait_for(lambda: demo.session.system.sim.base_moving, what="the walking base")
    assert demo.session.system.tasks.vor.enabled  # kept across the restart
    wait_for(lambda: demo.session.snapshot is not None
             and demo.session.snapshot.gen == demo.session.gen
             and demo.session.snapshot.base is not None
             and abs(demo.session.snapshot.base[1][2]) > 1e-4, what="the base moving")

    time.sleep(1.5)  # let the plots fill
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "web_e2e.png"))
    assert (ARTIFACTS / "web_e2e.png").stat().st_size > 10000
    rtf, fps = demo.session.stats.real_time_factor(), demo.session.stats.camera_fps()
    print(f"with a browser connected: real-time factor {rtf:.2f}, cameras {fps:.1f} fps")
    # the loop runs with a browser connected and stays paced; how close to 1 depends on the
    # machine's load (a figure: printed above; ≈ 1.0 on a quiet machine)
    assert 0.05 < rtf < 1.3
