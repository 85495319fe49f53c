"""Access control of the shipped Mosquitto configuration, against the real broker (issue 16).

Debian's mosquitto runs the shipped drop-in (systemd/mosquitto/mower-ctl.conf) with the shipped
ACL template rendered for the robots mower1 and mower2 (tests/mqtt_broker.py), on 127.0.0.1
only. The clients are plain paho clients: nothing of mower_ctl is involved.

What Mosquitto 2.0.11 does, as these tests observe it: a refused CONNECT (anonymous, or a wrong
password) gets CONNACK "Not authorized" under MQTT 3.1.1 and 5. A PUBLISH the ACL denies is
dropped; under 3.1.1 a QoS 1 one is still acknowledged with a plain PUBACK (3.1.1 has no reason
codes), under MQTT 5 the PUBACK carries 135 "Not authorized". A SUBSCRIBE to a topic the ACL
does not let the user read is granted, and nothing published there is delivered to it. So a
denial is asserted by absence, AFTER a message sent later on the same path by an allowed client
has arrived: the broker handles one connection's packets and delivers in order, and the denied
publish was acknowledged before the allowed one was sent.
"""

from __future__ import annotations

import json
import signal
import socket
import ssl
import subprocess
import sys
import time
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest

from tests.mqtt_broker import (
    SHIPPED_ACL,
    SHIPPED_CONF,
    Broker,
    Peer,
    loopback_config,
    render_acl,
    tls_refusal,
)

ROBOTS = ("mower1", "mower2")
CMD1 = "mower/mower1/command"
STATE1 = "mower/mower1/state"
V311, V5 = mqtt.MQTTv311, mqtt.MQTTv5
NOT_AUTHORIZED = 135  # MQTT 5 reason code 0x87; paho maps 3.1.1's CONNACK 5 to it too


def command(cid: str, what: str = "pause") -> str:
    return json.dumps({"id": cid, "command": what})


@pytest.fixture
def broker(tmp_path: Path):
    with Broker(tmp_path, robot_ids=ROBOTS) as b:
        yield b


def test_acl_template_renders_one_robot_block_per_id():
    text = render_acl(SHIPPED_ACL.read_text(), ROBOTS)
    users = [ln.split()[1] for ln in text.splitlines() if ln.startswith("user ")]
    assert users == ["mower1", "mower2", "operator", "viewer", "homeassistant"]
    assert "@ROBOT_ID@" not in text
    assert "topic read mower/mower2/command" in text.splitlines()
    assert "topic write mower/mower1/state" in text.splitlines()
    # the page's controls: read by who may command (operator: mower/#), not by the viewer
    viewer = text[text.index("\nuser viewer") :].split("\nuser ")[1].splitlines()
    assert "topic read mower/+/map" in viewer and not [ln for ln in viewer if "controls" in ln]
    # nothing before the first user line: no rule for anonymous clients
    first_user = text.index("\nuser ")
    assert not [ln for ln in text[:first_user].splitlines() if ln and not ln.startswith("#")]
    with pytest.raises(ValueError, match="robot ids"):
        render_acl(SHIPPED_ACL.read_text(), ["mower/1"])


def test_shipped_dropin_binds_loopback_and_refuses_anonymous_clients(tmp_path: Path):
    shipped = SHIPPED_CONF.read_text()
    lines = loopback_config(shipped, 1234, tmp_path / "pw", tmp_path / "acl", 1235)
    assert "listener 1234 127.0.0.1" in lines
    assert "allow_anonymous false" in lines and "per_listener_settings false" in lines
    listeners = [ln for ln in lines if ln.startswith("listener")]
    assert listeners == ["listener 1234 127.0.0.1", "listener 1235 127.0.0.1"]
    # the operator page's listener speaks WebSockets, the controller's plain MQTT
    ws = lines.index("listener 1235 127.0.0.1")
    assert lines[ws + 1] == "protocol websockets" and "protocol websockets" not in lines[:ws]
    # a LAN listener left uncommented is not something a test may bind
    with pytest.raises(ValueError, match="expected listener"):
        loopback_config(shipped + "listener 1883 0.0.0.0\n", 1234, tmp_path, tmp_path, 1235)


@pytest.mark.parametrize("protocol", [V311, V5], ids=["mqtt311", "mqtt5"])
def test_anonymous_and_wrong_password_are_refused(broker: Broker, protocol: int):
    for user, password in ((None, None), ("operator", "not-the-password"), ("nobody", "x")):
        peer = Peer(broker, user, password=password, protocol=protocol)
        rc = peer.connect()
        peer.close()
        assert rc.is_failure and rc.value == NOT_AUTHORIZED, (user, rc, broker.log_tail())
    with Peer(broker, "operator", protocol=protocol) as ok:  # the right password: accepted
        assert [rc.value for rc in ok.connacks] == [0]


def test_viewer_reads_retained_state_but_its_command_never_reaches_the_robot(broker: Broker):
    with (
        Peer(broker, "mower1") as robot,
        Peer(broker, "viewer") as viewer,
        Peer(broker, "operator") as operator,
    ):
        state = json.dumps({"state": "IDLE", "reason": "waiting for start"})
        robot.publish(STATE1, state, retain=True)
        assert viewer.subscribe("mower/+/state").value == 1
        got = viewer.expect(STATE1)
        assert got.retain and json.loads(got.payload) == json.loads(state)

        assert robot.subscribe(CMD1).value == 1
        # 3.1.1: the broker acknowledges the denied QoS 1 publish like any other
        assert viewer.publish(CMD1, command("v1", "start")).value == 0
        assert operator.publish(CMD1, command("o1", "start")).value == 0
        assert json.loads(robot.expect(CMD1, command("o1", "start")).payload)["id"] == "o1"
        robot.absent(CMD1, command("v1", "start"))
        assert [json.loads(m.payload)["id"] for m in robot.messages if m.topic == CMD1] == ["o1"]


def test_viewer_cannot_publish_state(broker: Broker):
    with (
        Peer(broker, "mower1") as robot,
        Peer(broker, "viewer") as viewer,
        Peer(broker, "operator") as watcher,
    ):
        watcher.subscribe("mower/#")
        viewer.publish(STATE1, '{"state": "forged"}', retain=True)
        robot.publish(STATE1, '{"state": "IDLE"}', retain=True)
        watcher.expect(STATE1, '{"state": "IDLE"}')
        watcher.absent(STATE1, '{"state": "forged"}')
        viewer.publish("mower/mower1/events", '{"event": "forged"}')
        robot.publish("mower/mower1/events", '{"event": "real"}')
        watcher.expect("mower/mower1/events", '{"event": "real"}')
        watcher.absent("mower/mower1/events", '{"event": "forged"}')
    with Peer(broker, "viewer") as late:  # the retained state is the robot's, not the forgery
        late.subscribe(STATE1)
        assert late.expect(STATE1).payload == b'{"state": "IDLE"}'
        late.absent(STATE1, '{"state": "forged"}')


def test_mqtt5_denied_command_gets_puback_not_authorized(broker: Broker):
    with (
        Peer(broker, "mower1", protocol=V5) as robot,
        Peer(broker, "viewer", protocol=V5) as viewer,
        Peer(broker, "operator", protocol=V5) as operator,
    ):
        robot.subscribe(CMD1)
        denied = viewer.publish(CMD1, command("v5"))
        assert denied.is_failure and denied.value == NOT_AUTHORIZED, denied
        accepted = operator.publish(CMD1, command("o5"))
        assert accepted.value == 0, accepted  # 0 Success: it had a subscriber
        robot.expect(CMD1, command("o5"))
        robot.absent(CMD1, command("v5"))
    assert "Denied PUBLISH from viewer" in broker.log_tail(20000)


def test_another_robot_cannot_publish_or_read_mower1(broker: Broker):
    with (
        Peer(broker, "mower1") as mower1,
        Peer(broker, "mower2") as mower2,
        Peer(broker, "viewer") as viewer,
        Peer(broker, "operator") as operator,
    ):
        viewer.subscribe("mower/+/state")
        mower2.publish(STATE1, '{"state": "forged by mower2"}', retain=True)
        mower2.publish("mower/mower2/state", '{"state": "IDLE2"}')  # its own: allowed
        mower1.publish(STATE1, '{"state": "IDLE1"}')
        viewer.expect("mower/mower2/state", '{"state": "IDLE2"}')
        viewer.expect(STATE1, '{"state": "IDLE1"}')
        viewer.absent(STATE1, '{"state": "forged by mower2"}')

        # Mosquitto grants the subscription and filters at delivery
        assert mower2.subscribe(CMD1).value == 1
        assert mower2.subscribe("mower/mower2/command").value == 1
        assert mower1.subscribe(CMD1).value == 1
        operator.publish(CMD1, command("for-1"))
        operator.publish("mower/mower2/command", command("for-2"))
        mower1.expect(CMD1, command("for-1"))
        mower2.expect("mower/mower2/command", command("for-2"))
        mower2.absent(CMD1)
        mower1.absent("mower/mower2/command")


def test_home_assistant_birth_and_discovery(broker: Broker):
    discovery = "homeassistant/lawn_mower/mower1/mower/config"
    with (
        Peer(broker, "mower1") as robot,
        Peer(broker, "mower2") as mower2,
        Peer(broker, "homeassistant") as ha,
        Peer(broker, "operator") as operator,
    ):
        assert robot.subscribe("homeassistant/status").value == 1
        ha.subscribe("homeassistant/#")
        operator.publish("homeassistant/status", "offline")  # only Home Assistant may
        ha.publish("homeassistant/status", "online")
        robot.expect("homeassistant/status", "online")
        robot.absent("homeassistant/status", "offline")

        mower2.publish(discovery, '{"name": "forged"}', retain=True)
        robot.publish(discovery, '{"name": "mower1"}', retain=True)
        assert ha.expect(discovery, '{"name": "mower1"}').retain is False  # live, not retained
        ha.absent(discovery, '{"name": "forged"}')
        # Home Assistant commands like an operator
        robot.subscribe(CMD1)
        ha.publish(CMD1, command("ha", "start"))
        robot.expect(CMD1, command("ha", "start"))


ROBOT_PROCESS = r"""
import sys, time
import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion
port, user, pwfile = int(sys.argv[1]), sys.argv[2], sys.argv[3]
c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=user + "-process")
c.username_pw_set(user, open(pwfile).read().rstrip("\n"))
c.will_set(f"mower/{user}/availability", "offline", qos=1, retain=True)
c.connect("127.0.0.1", port, keepalive=10)
c.loop_start()
c.publish(f"mower/{user}/availability", "online", qos=1, retain=True).wait_for_publish(5)
print("online", flush=True)
time.sleep(60)
"""


def test_robot_last_will_reaches_viewer_when_its_connection_is_killed(broker: Broker):
    avail = "mower/mower1/availability"
    proc = subprocess.Popen(
        [sys.executable, "-c", ROBOT_PROCESS, str(broker.port), "mower1",
         str(broker.password_file("mower1"))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "online", (
            proc.stderr.read() if proc.poll() is not None else "no output"
        )
        with Peer(broker, "viewer") as viewer:
            viewer.subscribe(avail)
            assert viewer.expect(avail, "online").retain
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=5)
            got = viewer.expect(avail, "offline", timeout_s=3.0)
            assert not got.retain  # delivered live to a subscriber
        with Peer(broker, "viewer") as late:  # and kept: the will was retained
            late.subscribe(avail)
            got = late.expect(avail)
            assert got.payload == b"offline" and got.retain
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)


def test_restart_on_the_same_port_reconnects_and_retained_state_is_gone(broker: Broker):
    """persistence false: the retained state dies with the broker; the robot must publish it
    again after reconnecting (on the vehicle Debian keeps persistence true)."""
    port = broker.port
    robot = Peer(broker, "mower1", reconnect=True)
    assert robot.connect().value == 0
    try:
        robot.publish(STATE1, '{"state": "IDLE", "n": 1}', retain=True)
        with Peer(broker, "viewer") as before:
            before.subscribe(STATE1)
            assert before.expect(STATE1).retain
        assert broker.stop() == 0  # SIGTERM: a clean exit
        robot.wait_disconnected(1)
        broker.restart()
        assert broker.port == port
        assert robot.wait_connected(2, timeout_s=5.0).value == 0  # paho's reconnect, same URL
        with Peer(broker, "viewer") as viewer:
            viewer.subscribe(STATE1)
            viewer.absent(STATE1, within_s=0.5)  # nothing retained survived the restart
            robot.publish(STATE1, '{"state": "IDLE", "n": 2}', retain=True)
            got = viewer.expect(STATE1)
            assert got.payload == b'{"state": "IDLE", "n": 2}' and not got.retain
        with Peer(broker, "viewer") as late:
            late.subscribe(STATE1)
            got = late.expect(STATE1)
            assert got.payload == b'{"state": "IDLE", "n": 2}' and got.retain
    finally:
        robot.close()


def test_tls_with_the_test_ca_delivers_and_without_it_fails(tmp_path: Path):
    with Broker(tmp_path, robot_ids=ROBOTS, tls=True) as broker:
        assert broker.tls_url("operator") == f"mqtts://operator@127.0.0.1:{broker.tls_port}"
        with Peer(broker, "mower1") as robot, Peer(broker, "operator", tls=True) as operator:
            robot.subscribe(CMD1)
            operator.publish(CMD1, command("tls"))
            robot.expect(CMD1, command("tls"))
        err = tls_refusal(broker, "operator", ca_file=None)  # the system's CAs only
        assert isinstance(err, ssl.SSLCertVerificationError), err
        assert "certificate verify failed" in str(err)
        assert tls_refusal(broker, "operator", ca_file=broker.ca_file) is None
        assert "unknown ca" in broker.log_tail(20000)


def test_tls_client_certificate_required(tmp_path: Path):
    with Broker(tmp_path, robot_ids=ROBOTS, tls=True, client_cert=True) as broker:
        bare = Peer(broker, "operator", tls=True)
        bare.start()  # TLS 1.3: the handshake completes, then the broker drops the connection
        bare.wait_disconnected(1)
        bare.close()
        assert bare.connacks == []
        # the broker says why: no certificate. Once in CI (a loaded machine) the client had
        # hung up before the broker read its empty certificate, and the broker logged the
        # handshake's end instead ("unexpected eof while reading"): refused all the same
        deadline = time.monotonic() + 3.0
        while True:
            log = broker.log_tail(20000)
            why = [w for w in ("peer did not return a certificate", "unexpected eof") if w in log]
            if why or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        assert why and "Client connection from 127.0.0.1 failed" in log, log
        with Peer(broker, "operator", tls=True, client_cert=True) as ok:
            assert [rc.value for rc in ok.connacks] == [0]


def test_a_port_taken_before_the_first_start_moves_the_broker_and_never_on_restart(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """Other checkouts run their tests at the same time: a free port can be taken between
    choosing it and mosquitto binding it."""
    import tests.mqtt_broker as mb

    with socket.socket() as squatter:
        squatter.bind(("127.0.0.1", 0))
        squatter.listen()
        taken = squatter.getsockname()[1]
        ports = iter([taken])
        real = mb.free_port
        monkeypatch.setattr(mb, "free_port", lambda: next(ports, None) or real())
        broker = Broker(tmp_path, robot_ids=ROBOTS)
        assert broker.port == taken
        with broker:
            assert broker.port != taken
            with Peer(broker, "operator") as operator:
                assert [rc.value for rc in operator.connacks] == [0]
            broker.stop()
            port = broker.port
        with socket.socket() as squatter2:  # now the restart's port is taken: it must fail
            squatter2.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # past TIME_WAIT
            squatter2.bind(("127.0.0.1", port))
            squatter2.listen()
            with pytest.raises(AssertionError, match="Address already in use"):
                broker.start()
            assert broker.port == port
