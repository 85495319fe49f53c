"""The operator's page as a person uses it: a real headless Chromium (tests/system/browser.py)
on the page served by ``mower-ctl web``, talking MQTT over the real Mosquitto's WebSockets
listener (tests/mqtt_broker.py: the shipped drop-in and ACL) to a ``--sim --realtime`` robot
driving the example block. A viewer account on plain MQTT (a paho Peer) records what the
robot published, to check what the page draws against it.

One robot, one broker, one browser for the module (fixtures); the tests run in file order,
each leaving the robot where the next one starts (running, then paused and running again,
then aborted). Wall-clock throughout: asserted are states, results, positions, counts; the
first state's time after a page load is measured and printed, not asserted against a bound.
Screenshots at 390x844 and 1366x768 go to $MOWER_WEB_SHOTS (default out/web/)."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mower_ctl.config import CONFIG_DIR
from tests.mqtt_broker import Broker, Peer, free_port
from tests.system.browser import chromium
from tests.system.test_operator_broker import (
    CFG,
    STOP_BOUND_S,
    UP_S,
    Robot,
    payloads,
    scenario,
    wait_state,
    watch,
)

pytestmark = pytest.mark.timeout(300)
REPO = Path(__file__).resolve().parents[2]
BLOCK = CONFIG_DIR / "maps" / "example_block.geojson"
SHOTS = Path(os.environ.get("MOWER_WEB_SHOTS") or REPO / "out" / "web")
PHONE, LAPTOP = (390, 844), (1366, 768)
WAIT_S = 8.0  # for the page to show what the robot published (the robot is at 5 Hz)


class Site:
    """The broker, the robot, the page's server, a viewer recording, and the browser."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.broker = Broker(tmp, tls=True).start()  # tls: the wss listener too
        self.cfg, self.port = self.web_config("web", self.broker.ws_url())
        self.robot = Robot(self.broker, "mower1", tmp, scenario(tmp, 8.0), duration_s=280,
                           cfg=self.cfg, block_map=BLOCK)  # fmt: skip
        self.servers: list[tuple[subprocess.Popen, object]] = []
        self.url = self.serve(self.cfg, f"http://127.0.0.1:{self.port}/")
        self.viewer = watch(self.broker, "mower1")
        self.viewer.subscribe("mower/mower1/map")
        self.driver = None

    def web_config(self, name: str, ws_url: str, **web) -> tuple[Path, int]:
        """The simulation's configuration with a web section: the page on a free port."""
        raw = yaml.safe_load((CONFIG_DIR / "sim.yaml").read_text())
        port = free_port()
        raw["web"] = {"bind_address": "127.0.0.1", "port": port, "broker_ws_url": ws_url,
                      **web}  # fmt: skip
        path = self.tmp / f"{name}.yaml"
        path.write_text(yaml.safe_dump(raw))
        return path, port

    def serve(self, cfg: Path, url: str) -> str:
        """``mower-ctl web --config cfg`` as its own process, until close()."""
        out = open(self.tmp / f"{cfg.stem}.log", "w")  # noqa: SIM115 (closed in close)
        proc = subprocess.Popen(
            [sys.executable, "-m", "mower_ctl.cli", "web", "--config", str(cfg)],
            cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.servers.append((proc, out))
        deadline = time.monotonic() + UP_S
        while not _listening(int(url.rsplit(":", 1)[1].strip("/"))):
            assert proc.poll() is None and time.monotonic() < deadline, (
                f"mower-ctl web did not listen: {(self.tmp / f'{cfg.stem}.log').read_text()}"
            )
            time.sleep(0.1)
        return url

    def close(self) -> None:
        if self.driver is not None:
            self.driver.quit()
        self.server_rc = []
        for proc, out in self.servers:
            proc.send_signal(signal.SIGTERM)
            self.server_rc.append(proc.wait(10))
            out.close()
        self.summary = self.robot.finish()
        self.viewer.close()
        self.broker.stop()


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("web")
    s = Site(tmp)
    try:
        s.driver = chromium(*LAPTOP)
        wait_state(s.viewer, "mower1", "IDLE", UP_S)
        yield s
    finally:
        s.close()
    assert set(s.server_rc) == {0}  # SIGTERM ends the page's servers cleanly


def js(site: Site, expr: str):
    return site.driver.execute_script(f"return {expr};")


def published_pose(site: Site, t_s: float) -> dict:
    """The pose of the state the robot published at ``t_s``, as the test's own subscriber
    got it (the browser may have had it first: wait for it)."""
    deadline = time.monotonic() + WAIT_S
    while True:
        for s in payloads(site.viewer, "mower1", "state"):
            if s["t_s"] == t_s:
                return s["pose"]
        assert time.monotonic() < deadline, f"no state at t {t_s} reached the test's subscriber"
        time.sleep(0.05)


def until(site: Site, expr: str, what: str, timeout_s: float = WAIT_S):
    """Poll a JavaScript expression in the page until it is truthy; its value."""
    deadline = time.monotonic() + timeout_s
    while True:
        v = js(site, expr)
        if v:
            return v
        if time.monotonic() > deadline:
            shot(site, f"failed-{what.replace(' ', '-')[:40]}")
            raise AssertionError(f"the page did not show {what} within {timeout_s} s; "
                                 f"got {js(site, 'document.body.innerText')!r}")  # fmt: skip
        time.sleep(0.1)


def text(site: Site, element_id: str) -> str:
    return js(site, f"document.getElementById('{element_id}').textContent")


def shot(site: Site, name: str) -> Path:
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / f"{name}.png"
    site.driver.save_screenshot(str(path))
    return path


def log_in(site: Site, user: str, password: str | None = None) -> None:
    d = site.driver
    d.get(site.url + "config.json")  # the page's origin without its script: log out there
    js(site, "sessionStorage.clear()")
    d.get(site.url)
    until(site, "!document.getElementById('login').hidden", "the log-in form")
    from selenium.webdriver.common.by import By

    d.find_element(By.ID, "user").send_keys(user)
    d.find_element(By.ID, "password").send_keys(password or site.broker.password(user))
    d.find_element(By.ID, "login-button").click()


def click(site: Site, command: str) -> None:
    """Press a command's button, once it is enabled (the controls came: this account may)."""
    from selenium.webdriver.common.by import By

    until(site, f"!document.querySelector(\"button.cmd[data-cmd='{command}']\").disabled",
          f"the {command} button enabled")  # fmt: skip
    site.driver.find_element(By.CSS_SELECTOR, f"button.cmd[data-cmd='{command}']").click()


def result_text(site: Site, prefix: str) -> str:
    """The result line once it answers ``prefix`` (the command's word) beyond 'sent'."""
    return until(
        site,
        f"(t => t.startsWith('{prefix}:') && !t.includes('waiting') ? t : '')"
        "(document.getElementById('result').textContent)",
        f"the result of {prefix}",
    )


def shown_state(site: Site) -> str:
    return js(site, "document.getElementById('state').dataset.state || ''")


def test_a_wrong_password_is_refused_at_log_in(site):
    log_in(site, "operator", "not-the-password")
    err = until(site, "document.getElementById('login-error').textContent", "the refusal")
    assert "refused the account" in err and "operator" in err
    assert js(site, "document.getElementById('app').hidden") is True


def test_a_broker_out_of_reach_is_said_at_log_in(site):
    dead = f"ws://127.0.0.1:{free_port()}/"  # nothing listens there
    cfg, port = site.web_config("web-dead", dead)
    plain_url = site.url
    site.url = site.serve(cfg, f"http://127.0.0.1:{port}/")
    try:
        log_in(site, "operator")
        err = until(site, "document.getElementById('login-error').textContent", "the failure")
        assert err == f"Cannot reach the broker at {dead}; trying again…"
        assert js(site, "document.getElementById('app').hidden") is True
    finally:
        site.url = plain_url


def test_the_operator_starts_the_robot_and_its_drawn_position_follows_the_state(site):
    log_in(site, "operator")
    until(site, "document.getElementById('state').dataset.state === 'IDLE'", "IDLE")
    # the map: every tree of the block's rows, the boundary, the passes of the plan
    m = json.loads(site.viewer.expect("mower/mower1/map").payload)
    trees = sum(len(r["trees"]) for r in m["rows"])
    until(site, "window.mower.map", "the map")
    assert js(site, "document.querySelectorAll('#l-rows .tree').length") == trees > 20
    assert js(site, "document.querySelectorAll('#l-site .pass').length") == len(m["passes"])
    assert js(site, "document.querySelectorAll('#l-site .boundary').length") == 1
    click(site, "start")
    assert result_text(site, "start") == "start: accepted (starting the mission)"
    until(site, "document.getElementById('state').dataset.state === 'RUNNING'", "RUNNING")
    # the drawn robot is at the pose of a state the robot published, and it moves
    drawn = []
    for _ in range(2):
        time.sleep(2.0)
        drawn.append(js(site, "Object.assign({}, document.getElementById('robot-mark').dataset)"))
    for d in drawn:
        pose = published_pose(site, float(d["t"]))
        assert (float(d["x"]), float(d["y"])) == (pose["x_m"], pose["y_m"])
    moved = ((float(drawn[1]["x"]) - float(drawn[0]["x"])) ** 2
             + (float(drawn[1]["y"]) - float(drawn[0]["y"])) ** 2) ** 0.5  # fmt: skip
    assert moved > 0.5 * CFG.control.cruise_mps * 2.0
    assert text(site, "blade") == "ON"
    lat, lon = (float(v) for v in text(site, "position").split(" (")[0].split(", "))
    pose = published_pose(site, float(drawn[-1]["t"]))
    assert abs(lat - pose["lat_deg"]) < 1e-5 and abs(lon - pose["lon_deg"]) < 1e-5
    # the position's sigma, and across the rows when they hold the lane (one state's: the
    # page draws the text and the mark from a state at once)
    t, sigma = js(site, "[document.getElementById('robot-mark').dataset.t, "
                        "document.getElementById('sigma-text').textContent]")  # fmt: skip
    pose = published_pose(site, float(t))
    assert sigma.startswith(f"{100 * pose['sigma_m']:.1f} cm"), sigma
    if pose["lane_held"]:
        across = f"across the rows {100 * pose['sigma_across_rows_m']:.1f} cm"
        assert across in sigma, sigma
    else:
        assert "across" not in sigma, sigma
    assert js(site, "document.querySelectorAll('#l-path polyline').length") == 1
    # and it is seen: the footprint is drawn, of the outline's size on the map's scale
    box = js(site, "(r => [r.width, r.height])(document.getElementById('footprint')"
                   ".getBoundingClientRect())")  # fmt: skip
    assert min(box) > 3, box


def test_a_page_load_shows_the_first_state_quickly(site):
    site.driver.refresh()  # logged in already: the page connects with this tab's account
    ms = until(site, "window.mower && window.mower.firstStateMs", "a first state")
    nav = js(site, "performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd")
    print(f"\npage load on loopback: first state shown {ms} ms after the navigation began "
          f"(the page's DOM ready at {nav:.0f} ms)")  # fmt: skip
    assert nav < ms  # the state came over the broker after the page itself, not from cache
    assert shown_state(site) == "RUNNING"


def test_pause_stops_the_robot_resume_moves_it_and_the_progress_grows(site):
    click(site, "pause")
    assert result_text(site, "pause").startswith("pause: accepted (pausing")
    until(site, "document.getElementById('state').dataset.state === 'PAUSED'", "PAUSED")
    assert "paused by an operator" in text(site, "reason")
    paused = wait_state(site.viewer, "mower1", "PAUSED", 5)
    time.sleep(STOP_BOUND_S + 0.5)
    held = [s for s in payloads(site.viewer, "mower1", "state")
            if s["t_s"] >= paused["t_s"] + STOP_BOUND_S]  # fmt: skip
    assert held and max(abs(s["speed_mps"]) for s in held) < 0.02  # the robot stands
    assert all(s["state"] == "PAUSED" and not s["blade_on"] for s in held)
    assert text(site, "speed") == "0.00 m/s" and text(site, "blade") == "off"
    # where it stopped is drawn: a stop marker at the stop's position
    assert js(site, "document.querySelectorAll('#l-stops circle').length") >= 1
    before = float(js(site, "document.getElementById('mission').dataset.percent"))
    click(site, "resume")
    assert result_text(site, "resume").startswith("resume: accepted")
    until(site, "document.getElementById('state').dataset.state === 'RUNNING'", "RUNNING again",
          timeout_s=CFG.safety.resume_delay_s + WAIT_S)  # fmt: skip
    until(site, f"Number(document.getElementById('mission').dataset.percent) > {before + 0.5}",
          "the mission's progress growing", timeout_s=15)  # fmt: skip
    assert text(site, "mission").startswith("Pass 1 of ")


def test_reset_asks_first_and_shows_the_robots_refusal(site):
    from selenium.webdriver.common.by import By

    d = site.driver
    n_results = len(payloads(site.viewer, "mower1", "command/result"))
    click(site, "reset")
    assert js(site, "document.getElementById('confirm').open") is True
    d.find_element(By.ID, "confirm-no").click()
    assert result_text(site, "reset") == "reset: not sent"
    click(site, "reset")
    d.find_element(By.ID, "confirm-yes").click()
    assert result_text(site, "reset") == "reset: refused: no fault latched (RUNNING)"
    got = payloads(site.viewer, "mower1", "command/result")[n_results:]
    assert [(r["command"], r["accepted"]) for r in got] == [("reset", False)]  # one sent


def test_screenshots_at_a_phone_and_a_laptop_size(site):
    until(site, "Number(document.getElementById('l-coverage').dataset.points) > 10",
          "the mowed track", timeout_s=10)  # fmt: skip
    for name, (w, h), mobile in (("phone-390x844", PHONE, True),
                                 ("laptop-1366x768", LAPTOP, False)):  # fmt: skip
        # the viewport of that device (a headless window is at least 500 px wide)
        site.driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                                    {"width": w, "height": h, "deviceScaleFactor": 1,
                                     "mobile": mobile})  # fmt: skip
        time.sleep(0.5)
        assert js(site, "[window.innerWidth, window.innerHeight]") == [w, h]
        # nothing wider than the screen, and the buttons are large touch targets
        assert js(site, "document.documentElement.scrollWidth") <= w
        sizes = js(
            site,
            "[...document.querySelectorAll('button.cmd')].map(b => "
            "[b.getBoundingClientRect().width, b.getBoundingClientRect().height])",
        )
        assert len(sizes) == 6 and min(min(s) for s in sizes) >= 56, sizes
        path = shot(site, name)
        assert path.stat().st_size > 10_000
        print(f"\nscreenshot: {path}")
    site.driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


def test_abort_asks_first_and_ends_the_mission(site):
    from selenium.webdriver.common.by import By

    click(site, "abort")
    site.driver.find_element(By.ID, "confirm-yes").click()
    assert result_text(site, "abort").startswith("abort: accepted")
    until(site, "document.getElementById('state').dataset.state === 'IDLE'", "IDLE after abort",
          timeout_s=STOP_BOUND_S + WAIT_S)  # fmt: skip
    # a new mission, a new track: the mowed area is cleared
    until(site, "Number(document.getElementById('l-coverage').dataset.points) === 0",
          "the track cleared", timeout_s=5)  # fmt: skip


def test_a_viewer_sees_but_its_buttons_are_disabled_and_a_forged_command_is_refused(site):
    log_in(site, "viewer")
    until(site, "document.getElementById('state').dataset.state === 'IDLE'", "the state")
    until(site, "document.querySelectorAll('#l-rows .tree').length > 20", "the map")
    assert js(site, "[...document.querySelectorAll('button.cmd')].every(b => b.disabled)")
    assert "may watch, not command" in text(site, "role-note")
    # forged: the page's own send, past the disabled button; the broker drops it (MQTT 5
    # PUBACK: not authorized) and the robot never sees it
    cmd_id = js(site, "window.mower.send('start')")
    assert "refused by the broker" in result_text(site, "start")
    assert "Not authorized" in text(site, "result")
    time.sleep(1.0)
    assert not [r for r in payloads(site.viewer, "mower1", "command/result") if r["id"] == cmd_id]
    assert payloads(site.viewer, "mower1", "state")[-1]["state"] == "IDLE"
    assert "Denied PUBLISH from web-viewer-" in site.broker.log_tail(200_000)


def test_the_page_marks_the_state_stale_after_2_s_without_one(site):
    until(site, "document.getElementById('age').textContent.startsWith('state ')", "fresh")
    site.robot.proc.send_signal(signal.SIGSTOP)  # the robot freezes; its connection stays
    try:
        t0 = time.monotonic()
        until(site, "document.getElementById('age').textContent.startsWith('STALE')", "stale")
        assert time.monotonic() - t0 >= 1.5  # not before 2 s without a state (less a poll)
        assert js(site, "document.body.classList.contains('stale')") is True
    finally:
        site.robot.proc.send_signal(signal.SIGCONT)
    until(site, "document.getElementById('age').textContent.startsWith('state ')",
          "fresh again")  # fmt: skip
    assert js(site, "document.body.classList.contains('stale')") is False


def test_the_page_reconnects_after_the_broker_restarts(site):
    connects = js(site, "window.mower.connects")
    t_before = js(site, "window.mower.state.t_s")
    site.broker.kill()
    until(site, "document.getElementById('conn').textContent.includes('reconnecting')",
          "the lost broker")  # fmt: skip
    site.broker.start()
    until(site, f"window.mower.connects > {connects}", "a new connection", timeout_s=10)
    # the robot is back too (its backoff is at most 4 s) and the page shows its fresh state
    until(site, f"window.mower.state.t_s > {t_before} + 2", "a state after the restart",
          timeout_s=10)  # fmt: skip
    until(site, "document.getElementById('conn').textContent === 'connected'", "connected")
    until(site, "document.querySelectorAll('#l-rows .tree').length > 20", "the map again")


def spki_sha256(cert: Path) -> str:
    """The base64 SHA-256 of a certificate's public key (what Chromium pins by)."""
    pem = subprocess.run(["openssl", "x509", "-in", str(cert), "-pubkey", "-noout"],
                         capture_output=True, check=True, timeout=30).stdout  # fmt: skip
    der = subprocess.run(["openssl", "pkey", "-pubin", "-outform", "der"], input=pem,
                         capture_output=True, check=True, timeout=30).stdout  # fmt: skip
    return base64.b64encode(hashlib.sha256(der).digest()).decode()


def test_over_tls_the_page_is_https_and_talks_wss(site):
    """The page served over https with a certificate of the site's CA, the broker's wss
    listener of the same CA; the browser trusts that certificate (by its key: a headless
    Chromium has no CA store to add to) and nothing else."""
    ca = site.broker.ca
    cfg, port = site.web_config(
        "web-tls",
        site.broker.ws_url(tls=True),
        cert_file=str(ca.server_cert),
        key_file=str(ca.server_key),
    )
    url = site.serve(cfg, f"https://127.0.0.1:{port}/")
    pin = f"--ignore-certificate-errors-spki-list={spki_sha256(ca.server_cert)}"
    plain, plain_url = site.driver, site.url
    site.driver = chromium(*LAPTOP, extra=(pin,))
    try:
        site.url = url
        log_in(site, "operator")
        until(site, "document.getElementById('conn').textContent === 'connected'", "connected")
        until(site, "window.mower.state", "a state over wss")
        assert js(site, "location.protocol") == "https:"
        assert js(site, "window.mower.cfg.broker_ws_url").startswith("wss://127.0.0.1:")
        assert js(site, "window.mower.client.options.protocol") == "wss"
    finally:
        site.driver.quit()
        site.driver, site.url = plain, plain_url


def test_the_page_says_offline_when_the_robot_ends(site):
    """The robot's clean exit publishes ``offline`` (retained, as its last will would)."""
    until(site, "document.getElementById('conn').textContent === 'connected'", "connected")
    summary = site.robot.finish()
    assert summary["stop_signal"] == "sigterm"
    until(site, "document.getElementById('conn').textContent === 'robot offline'", "offline")
    assert js(site, "document.body.classList.contains('offline')") is True


def test_a_latched_fault_is_shown_with_its_reason(site):
    """The robot's own last state, turned into the FAULT a drive's over-current latches
    (operator_api's shape: the supervisor's word and the drive's detail), published on the
    robot's account (the robot has ended: nothing else writes there)."""
    last = payloads(site.viewer, "mower1", "state")[-1]
    detail = "drive node 1: fault (EMCY 0x2310 over-current)"
    fault = last | {"t_s": last["t_s"] + 1.0, "state": "FAULT", "reasons": ["drive_fault"],
                    "reason": detail, "activity": "error", "faults": [detail],
                    "blade_on": False}  # fmt: skip
    with Peer(site.broker, "mower1") as robot:
        assert robot.publish("mower/mower1/state", json.dumps(fault), retain=True).value == 0
    until(site, "document.getElementById('state').dataset.state === 'FAULT'", "the fault")
    assert text(site, "state") == "Fault" and text(site, "reason") == "a drive fault"
    assert text(site, "faults") == detail
    assert js(site, "document.getElementById('statebox').className") == "state-FAULT"
