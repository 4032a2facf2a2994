"""The meshcat viewer in a real browser: headless Chromium loads the page and the robot is in the scene."""

from __future__ import annotations

import shutil
import socket
import time

import numpy as np
import pytest

from crocas import models

CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
                 "--window-size=800,600")
SCENE_JS = """
if (typeof viewer === 'undefined') { return null; }
const meshes = [];
viewer.scene.traverse(o => { if (o.isMesh) { meshes.push(o.parent ? o.parent.name : o.name); } });
return meshes;
"""


def chrome():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    binary, driver = shutil.which("chromium"), shutil.which("chromedriver")
    assert binary and driver, "Chromium and ChromeDriver are installed by `make test` (apt packages chromium, chromium-driver)"
    opts = Options()
    opts.binary_location = binary
    for a in CHROMIUM_ARGS:
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(driver), options=opts)


def scene_meshes(drv, at_least: int = 1) -> list[str]:
    """Names of the meshes' parents in the browser's three.js scene, once ``at_least`` arrived."""
    meshes = None
    for _ in range(80):
        meshes = drv.execute_script(SCENE_JS)
        if meshes and len(set(meshes)) >= at_least:
            break
        time.sleep(0.25)
    return meshes or []


def test_robot_geometry_is_in_the_browser_scene(tmp_path):
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    geoms = {g.name for g in robot.visual_model.geometryObjects}
    with models.Viewer(robot) as viewer:
        assert viewer.url.startswith("http://127.0.0.1:")
        drv = chrome()
        try:
            drv.get(viewer.url)
            meshes = scene_meshes(drv)
            assert meshes, "no mesh arrived in the browser's scene"
            assert geoms <= set(meshes), f"missing in the scene: {sorted(geoms - set(meshes))[:5]}"
            viewer.play(np.tile(np.concatenate([robot.q0, np.zeros(7)]), (3, 1)), dt=0.01)
            png = tmp_path / "viewer.png"
            drv.save_screenshot(str(png))
            from PIL import Image

            pixels = np.asarray(Image.open(png).convert("RGB")).reshape(-1, 3)
            assert len(np.unique(pixels, axis=0)) > 50  # a rendered scene, not a blank page
        finally:
            drv.quit()
        port = int(viewer.url.split(":")[2].split("/")[0])
    # the server is gone after close(): the port no longer accepts connections
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0


def test_viewer_servers_listen_on_loopback_only():
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    with models.Viewer(robot) as viewer:
        port = int(viewer.url.split(":")[2].split("/")[0])
        with open("/proc/net/tcp") as f:
            rows = [ln.split() for ln in f.readlines()[1:]]
        listening = [r[1] for r in rows if r[3] == "0A"]  # state LISTEN
        mine = [a for a in listening if int(a.split(":")[1], 16) == port]
        assert mine and all(a.split(":")[0] == "0100007F" for a in mine)  # 127.0.0.1


def test_pendulum_viewer_draws_every_link_where_the_kinematics_put_it():
    dyn = models.NLinkPendulumDynamics(3, lengths=[1.0, 0.8, 0.6])
    with models.PendulumViewer(dyn) as viewer:
        drv = chrome()
        try:
            drv.get(viewer.url)
            meshes = scene_meshes(drv, at_least=6)
            assert {f"link{i}" for i in range(3)} | {f"joint{i}" for i in range(3)} <= set(meshes)
            q = np.array([np.pi / 2, -0.3, 0.4])
            viewer.display(np.concatenate([q, np.zeros(3)]))
            tip = dyn.tip_positions(q)
            js = ("let p = null; viewer.scene.traverse(o => { if (o.name === 'joint2') { const v = new o.position.constructor();"
                  " o.getWorldPosition(v); p = [v.x, v.y, v.z]; } }); return p;")
            pos = None
            for _ in range(40):
                pos = drv.execute_script(js)
                if pos and abs(pos[0] - tip[2][0]) < 1e-3:
                    break
                time.sleep(0.25)
            # the viewer maps the pendulum plane (horizontal, vertical) to meshcat's (x, z); three.js is
            # y-up (meshcat rotates its z-up world), so in the browser that is (x, y) with z = 0
            assert pos is not None
            np.testing.assert_allclose(pos, [tip[2][0], tip[2][1], 0.0], atol=1e-3)
        finally:
            drv.quit()


def _world_position(drv, name: str, kind: str = "isMesh", want=None):
    js = ("let p = null; viewer.scene.traverse(o => { if (o.name === '%s') { const c = o.children.find(k => k.%s) || o;"
          " const v = new o.position.constructor(); c.getWorldPosition(v); p = [v.x, v.y, v.z]; } }); return p;") % (name, kind)
    pos = None
    for _ in range(40):
        pos = drv.execute_script(js)
        if pos is not None and (want is None or np.allclose(pos, want, atol=1e-3)):
            break
        time.sleep(0.25)
    return pos


def test_markers_paths_and_camera_reach_the_browser():
    """``add_marker``/``move_marker`` put a sphere where asked, ``add_path`` a line, ``add_arrow``/``move_arrow`` a
    cylinder from the origin to the scaled vector's tip, ``frame_camera`` moves meshcat's camera (meshcat's z-up world is three.js' (x, z, −y) in the browser)."""
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    with models.Viewer(robot) as viewer:
        drv = chrome()
        try:
            drv.get(viewer.url)
            scene_meshes(drv)
            to_browser = lambda p: [p[0], p[2], -p[1]]  # noqa: E731
            viewer.add_marker("goal", [0.4, 0.2, 0.5])
            assert _world_position(drv, "goal", want=to_browser([0.4, 0.2, 0.5])) == pytest.approx(to_browser([0.4, 0.2, 0.5]), abs=1e-3)
            viewer.move_marker("goal", [0.1, -0.3, 0.7])
            assert _world_position(drv, "goal", want=to_browser([0.1, -0.3, 0.7])) == pytest.approx(to_browser([0.1, -0.3, 0.7]), abs=1e-3)
            viewer.add_path("ee_path", np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5], [1.0, 0.0, 0.0]]))
            assert _world_position(drv, "ee_path", "isLine") is not None
            viewer.frame_camera([0.2, 0.0, 0.4], [2.2, 1.0, 1.4])
            js = "const v = new viewer.camera.position.constructor(); viewer.camera.getWorldPosition(v); return [v.x, v.y, v.z];"
            cam = None
            for _ in range(40):
                cam = drv.execute_script(js)
                if np.allclose(cam, to_browser([2.2, 1.0, 1.4]), atol=1e-3):
                    break
                time.sleep(0.25)
            np.testing.assert_allclose(cam, to_browser([2.2, 1.0, 1.4]), atol=1e-3)
            with pytest.raises(ValueError, match=r"markers\['goal'\]: expected positions of shape \(2, 3\)"):
                viewer.play(np.zeros((2, 14)), 0.01, markers={"goal": np.zeros((3, 3))})
            # an arrow from a contact point along its force, 0.01 m per N: its ends where they should be
            viewer.add_arrow("force", scale=0.01)
            origin, force = np.array([0.3, -0.1, 0.0]), np.array([5.0, -3.0, 20.0])
            viewer.move_arrow("force", origin, force)
            ends = "let p = null; viewer.scene.traverse(o => { if (o.name === 'force') { const c = o.children.find(k => k.isMesh);" \
                   " const a = new o.position.constructor(0, -0.5, 0), b = new o.position.constructor(0, 0.5, 0);" \
                   " c.localToWorld(a); c.localToWorld(b); p = [a.x, a.y, a.z, b.x, b.y, b.z]; } }); return p;"
            want = to_browser(origin) + to_browser(origin + 0.01 * force)
            got = None
            for _ in range(40):
                got = drv.execute_script(ends)
                if got is not None and np.allclose(got, want, atol=1e-6):
                    break
                time.sleep(0.25)
            np.testing.assert_allclose(got, want, atol=1e-6)
            with pytest.raises(ValueError, match=r"arrows\['force'\]: expected origins and vectors of shape \(2, 3\)"):
                viewer.play(np.zeros((2, 14)), 0.01, arrows={"force": (np.zeros((2, 3)), np.zeros((3, 3)))})
            with pytest.raises(ValueError, match="no arrow called 'torque'"):
                viewer.move_arrow("torque", origin, force)
        finally:
            drv.quit()
