// The operator's page: one more MQTT client of the robot's broker (docs/operator.md).
// It subscribes to the robot's retained state, map, coverage, controls and availability,
// its events and command results, and publishes the same command payloads as
// `mower-ctl ctl`. Nothing here decides anything for the robot: the broker's ACL says who
// may command (only who may command can read "controls", so a viewer's buttons stay
// disabled) and the robot answers every command with its result.
"use strict";

(() => {
  const STALE_MS = 2000; // a state older than this is marked stale
  const ANSWER_MS = 5000; // a command without a result by then: no answer
  const SVG = "http://www.w3.org/2000/svg";
  const KEY = "mower-ctl-login"; // sessionStorage: this tab only, cleared by "Log out"
  const STATE_WORDS = {
    INIT: "Starting up",
    IDLE: "Ready",
    RUNNING: "Mowing",
    PAUSED: "Paused",
    STOPPING: "Stopping",
    STOPPED: "Stopped",
    FAULT: "Fault",
  };
  const REASON_WORDS = {
    init: "starting up",
    lidar_stale: "the LiDAR is silent",
    lidar_blind: "the LiDAR cannot see",
    lidar_flooded: "the LiDAR link is flooded",
    imu_stale: "the IMU is silent",
    pose_stale: "no fresh position",
    pose_uncertain: "the position is too uncertain",
    gnss_lost: "no GNSS fix",
    pose_reset: "the position jumped",
    obstacle_stop_zone: "an obstacle in the stop zone",
    path_blocked: "no way past the obstacle",
    intrusion: "something came close",
    person_ahead: "a person ahead",
    drive_fault: "a drive fault",
    drive_heartbeat_lost: "a drive stopped answering",
    mission_complete: "the mission is complete",
    row_end_mismatch: "the row ends elsewhere than the map says",
    operator_pause: "paused by an operator",
    operator_stop: "stopped by an operator",
    operator_abort: "aborted by an operator",
    operator_link_lost: "the broker link was lost",
    corrections_stale: "RTK corrections too old",
    unheld_too_far: "too far without RTK fixed or the rows",
    sigterm: "the service was stopped",
    sigint: "interrupted",
  };
  const FIX_WORDS = {
    rtk_fixed: "RTK fixed",
    rtk_float: "RTK float",
    dgps: "DGPS",
    single: "GPS only",
    pps: "PPS",
    dead_reckoning: "dead reckoning",
    manual: "manual",
    simulation: "simulation",
    none: "no fix",
  };

  const $ = (id) => document.getElementById(id);
  // the page's whole state; window.mower for the tests and for a curious operator
  const view = {
    cfg: null,
    client: null,
    user: "",
    robot: "",
    topics: null,
    connected: false,
    everConnected: false,
    availability: null,
    controls: null,
    map: null,
    coverage: null,
    state: null,
    stateAt: null, // performance.now() of the newest state
    firstStateMs: null, // ms from the navigation's start to the first state shown
    connects: 0,
    pending: new Map(), // command id -> {word, timer}
    seq: 0,
    session: Math.random().toString(36).slice(2, 8),
    send,
  };
  window.mower = view;

  function el(name, attrs, parent) {
    const e = document.createElementNS(SVG, name);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  }
  const pts = (list) => list.map((p) => `${p[0]},${p[1]}`).join(" ");
  const words = (r) => REASON_WORDS[r] || String(r).replace(/_/g, " ");

  function topicsOf(robot) {
    const b = `mower/${robot}`;
    return {
      state: `${b}/state`,
      command: `${b}/command`,
      result: `${b}/command/result`,
      availability: `${b}/availability`,
      map: `${b}/map`,
      coverage: `${b}/coverage`,
      controls: `${b}/controls`,
    };
  }

  function brokerUrl(cfg) {
    if (cfg.broker_ws_url) return cfg.broker_ws_url;
    const tls = location.protocol === "https:";
    return `${tls ? "wss" : "ws"}://${location.hostname}:${tls ? 9443 : 9001}/`;
  }

  // ------------------------------------------------------------------ the connection

  function connect(user, password) {
    if (view.client) view.client.end(true);
    view.user = user;
    view.controls = null;
    view.availability = null;
    view.connected = false;
    const url = brokerUrl(view.cfg);
    let answered = false; // this log-in got a CONNACK (accepted or refused)
    $("login-error").textContent = "";
    const c = mqtt.connect(url, {
      username: user,
      password,
      protocolVersion: 5,
      clientId: `web-${user}-${view.session}`.slice(0, 64),
      clean: true,
      keepalive: 10,
      reconnectPeriod: 1000,
      connectTimeout: 4000,
      resubscribe: false, // subscribed again on every connect, below
    });
    view.client = c;
    c.on("connect", () => {
      answered = true;
      view.connected = true;
      view.everConnected = true;
      view.connects += 1;
      sessionStorage.setItem(KEY, JSON.stringify({ user, password }));
      showApp();
      const t = view.topics;
      c.subscribe(
        [t.state, t.result, t.availability, t.map, t.coverage, t.controls],
        { qos: 1 },
      );
      renderConn();
    });
    c.on("reconnect", renderConn);
    c.on("close", () => {
      view.connected = false;
      if (!answered && view.client === c && !$("login").hidden) {
        $("login-error").textContent = `Cannot reach the broker at ${url}; trying again…`;
      }
      renderConn();
    });
    c.on("error", (err) => {
      // a refused log-in (MQTT 5: 134 bad user name or password, 135 not authorized)
      if (err && (err.code === 134 || err.code === 135 || err.code === 4 || err.code === 5)) {
        answered = true;
        c.end(true);
        view.client = null;
        sessionStorage.removeItem(KEY);
        showLogin(`The broker refused the account "${user}": ${err.message}`);
      }
    });
    c.on("message", onMessage);
    renderConn();
  }

  function onMessage(topic, payload) {
    const t = view.topics;
    const text = new TextDecoder().decode(payload);
    if (topic === t.availability) {
      view.availability = text;
      renderConn();
      return;
    }
    let msg;
    try {
      msg = JSON.parse(text);
    } catch (_e) {
      return; // not ours to show
    }
    if (topic === t.state) onState(msg);
    else if (topic === t.map) drawMap(msg);
    else if (topic === t.coverage) drawCoverage(msg);
    else if (topic === t.controls) {
      view.controls = msg;
      renderButtons();
    } else if (topic === t.result) onResult(msg);
  }

  function onState(s) {
    view.state = s;
    view.stateAt = performance.now();
    drawState(s);
    if (view.firstStateMs === null) view.firstStateMs = Math.round(view.stateAt);
    renderConn();
  }

  // ------------------------------------------------------------------ commands

  function send(word) {
    const c = view.client;
    const out = $("result");
    if (!c || !view.connected) {
      show(out, "refused", `${word}: not connected to the broker`);
      return null;
    }
    const id = `web-${view.session}-${++view.seq}`;
    const timer = setTimeout(() => {
      if (view.pending.delete(id)) show(out, "refused", `${word}: no answer from the robot`);
    }, ANSWER_MS);
    view.pending.set(id, { word, timer });
    show(out, "", `${word}: sent, waiting for the robot…`);
    c.publish(view.topics.command, JSON.stringify({ id, command: word }), { qos: 1 }, (err) => {
      if (err && view.pending.has(id)) {
        clearTimeout(view.pending.get(id).timer);
        view.pending.delete(id);
        show(out, "refused", `${word}: refused by the broker (${err.message})`);
      }
    });
    return id;
  }

  function onResult(r) {
    const p = view.pending.get(r.id);
    if (!p) return; // another client's command
    clearTimeout(p.timer);
    view.pending.delete(r.id);
    const out = $("result");
    if (r.accepted) show(out, "accepted", `${r.command}: accepted (${r.reason})`);
    else show(out, "refused", `${r.command || p.word}: refused: ${r.reason}`);
  }

  function show(node, cls, text) {
    node.className = cls;
    node.textContent = text;
  }

  function ask(word) {
    const d = $("confirm");
    $("confirm-text").textContent =
      word === "abort"
        ? "Abort the mission? The robot stops and the mission ends (a start begins it again)."
        : "Reset the latched fault? Only do this once its cause is cleared.";
    $("confirm-yes").textContent = word === "abort" ? "Abort" : "Reset";
    d.onclose = () => {
      if (d.returnValue === "yes") send(word);
      else show($("result"), "", `${word}: not sent`);
    };
    d.returnValue = "";
    show($("result"), "", `${word}: waiting for your confirmation`);
    d.showModal();
  }

  function renderButtons() {
    const can = Boolean(view.controls && view.connected);
    const known = new Set(view.controls ? view.controls.commands : []);
    for (const b of document.querySelectorAll("button.cmd")) {
      b.disabled = !(can && known.has(b.dataset.cmd));
    }
    $("role-note").textContent =
      view.connected && !view.controls
        ? `The account "${view.user}" may watch, not command: the controls are disabled.`
        : "";
  }

  // ------------------------------------------------------------------ connection health

  function renderConn() {
    const conn = $("conn");
    const age = $("age");
    const online = view.availability === "online";
    if (!view.client) show(conn, "badge bad", "not connected");
    else if (!view.connected) show(conn, "badge bad", "broker lost: reconnecting");
    else if (view.availability === "offline") show(conn, "badge bad", "robot offline");
    else if (online) show(conn, "badge ok", "connected");
    else show(conn, "badge warn", "connected, robot unknown");
    let stale = true;
    if (view.stateAt === null) show(age, "badge warn", "no state yet");
    else {
      const ms = performance.now() - view.stateAt;
      stale = ms > STALE_MS;
      const s = (ms / 1000).toFixed(1);
      show(age, stale ? "badge bad" : "badge ok", stale ? `STALE: no state for ${s} s` : `state ${s} s old`);
    }
    document.body.classList.toggle("stale", stale && view.stateAt !== null);
    document.body.classList.toggle("offline", view.availability === "offline");
    $("who").textContent = view.user ? `as ${view.user}` : "";
    renderButtons();
  }

  // ------------------------------------------------------------------ the panel

  function fmtTime(s) {
    if (s === null || s === undefined) return "";
    const m = Math.floor(s / 60);
    return m > 0 ? `about ${m} min ${Math.round(s % 60)} s left` : `about ${Math.round(s)} s left`;
  }

  function drawState(s) {
    const box = $("statebox");
    box.className = `state-${s.state}`;
    $("state").textContent = STATE_WORDS[s.state] || s.state;
    $("state").dataset.state = s.state;
    const why = (s.reasons || []).map(words).join(", ");
    $("reason").textContent = why || (s.state === "RUNNING" ? "all clear" : "");
    const m = s.mission;
    if (m) {
      let lane = "";
      const p = view.map && view.map.passes[m.pass - 1];
      if (p && view.map.lanes.length > 1) {
        lane = ` · lane ${p.lane} (${p.lane_index + 1} of ${view.map.lanes.length})`;
      }
      $("mission").textContent = m.complete
        ? "Mission complete"
        : `Pass ${m.pass} of ${m.passes}${lane} · ${(m.percent || 0).toFixed(1)} % done`;
      $("mission").dataset.percent = m.percent || 0;
      $("progress").value = m.percent || 0;
      $("time-left").textContent = m.complete ? "" : fmtTime(m.time_left_s);
    }
    const g = s.gnss || {};
    $("gnss").textContent = `${FIX_WORDS[g.fix] || g.fix}, ${g.satellites} satellites`;
    $("corr").textContent =
      g.correction_age_s === null || g.correction_age_s === undefined
        ? "none"
        : `${g.correction_age_s.toFixed(1)} s old`;
    $("blade").textContent = s.blade_on ? "ON" : "off";
    $("speed").textContent = s.speed_mps === null ? "—" : `${s.speed_mps.toFixed(2)} m/s`;
    $("nearest").textContent =
      s.nearest_obstacle_m === null ? "none in view" : `${s.nearest_obstacle_m.toFixed(1)} m`;
    const pose = s.pose || {};
    $("position").textContent =
      pose.lat_deg === null || pose.lat_deg === undefined
        ? "unknown"
        : `${pose.lat_deg.toFixed(7)}, ${pose.lon_deg.toFixed(7)} (WGS84)`;
    const sig = pose.sigma_m;
    const across = pose.sigma_across_rows_m;
    const cm = (m) => `${(m * 100).toFixed(1)} cm`;
    $("sigma-text").textContent =
      (sig === null || sig === undefined ? "unknown" : cm(sig)) +
      (across === null || across === undefined ? "" : `; across the rows ${cm(across)} (held by the trunk rows)`);
    const faults = $("faults");
    const latched = s.faults || [];
    faults.textContent = latched.length ? latched.join("; ") : "none";
    faults.className = latched.length ? "has" : "";
    const stops = $("stops");
    stops.replaceChildren(
      ...(s.stops || [])
        .slice()
        .reverse()
        .map((st) => {
          const li = document.createElement("li");
          li.textContent = `${st.t_s.toFixed(1)} s: ${st.reason.split(", ").map(words).join(", ")}`;
          return li;
        }),
    );
    drawRobot(s);
  }

  // ------------------------------------------------------------------ the map (ENU metres)

  function fit(points) {
    if (!points.length) return;
    let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
    for (const [x, y] of points) {
      x0 = Math.min(x0, x);
      y0 = Math.min(y0, y);
      x1 = Math.max(x1, x);
      y1 = Math.max(y1, y);
    }
    const pad = Math.max(1.0, 0.03 * Math.max(x1 - x0, y1 - y0));
    // the world group flips y (north up): the view box runs from -north to -south
    $("map").setAttribute(
      "viewBox",
      `${x0 - pad} ${-y1 - pad} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`,
    );
  }

  function drawMap(m) {
    view.map = m;
    const site = $("l-site");
    const rows = $("l-rows");
    site.replaceChildren();
    rows.replaceChildren();
    if (m.boundary) el("polygon", { class: "boundary", points: pts(m.boundary) }, site);
    for (const h of m.headlands) el("polygon", { class: "headland", points: pts(h) }, site);
    for (const l of m.lanes) el("polygon", { class: "lane", points: pts(l.polygon) }, site);
    for (const k of m.keepouts) el("polygon", { class: "keepout", points: pts(k) }, site);
    for (const t of m.turns) el("polyline", { class: "turn", points: pts(t) }, site);
    for (const p of m.passes) {
      el("line", { class: "pass", x1: p.start[0], y1: p.start[1], x2: p.end[0], y2: p.end[1] }, site);
    }
    for (const r of m.rows) {
      el("polyline", { class: "row", points: pts(r.line) }, rows);
      for (const [x, y] of r.trees) el("circle", { class: "tree", cx: x, cy: y, r: 0.18 }, rows);
    }
    const o = m.outline;
    const fp = $("footprint");
    fp.setAttribute("x", -o.rear_m);
    fp.setAttribute("y", -o.half_width_m);
    fp.setAttribute("width", o.front_m + o.rear_m);
    fp.setAttribute("height", 2 * o.half_width_m);
    $("heading").setAttribute(
      "d",
      `M ${o.front_m} 0 L ${o.front_m * 0.1} ${o.half_width_m * 0.6} L ${o.front_m * 0.1} ${-o.half_width_m * 0.6} Z`,
    );
    fit(m.boundary || m.rows.flatMap((r) => r.line));
    if (view.coverage) drawCoverage(view.coverage);
    if (view.state) drawState(view.state);
  }

  function drawCoverage(c) {
    view.coverage = c;
    const g = $("l-coverage");
    g.replaceChildren();
    g.dataset.points = c.points;
    for (const t of c.tracks) {
      if (t.length === 1) t.push(t[0]);
      el("polyline", { points: pts(t), "stroke-width": c.cut_width_m }, g);
    }
  }

  const TREE_MATCH_M = 0.35; // an obstacle this close to a mapped tree is that tree

  function isMappedTree(o) {
    if (!view.map) return false;
    for (const r of view.map.rows) {
      for (const [x, y] of r.trees) {
        if (Math.hypot(o.x_m - x, o.y_m - y) < TREE_MATCH_M) return true;
      }
    }
    return false;
  }

  function drawRobot(s) {
    const mark = $("robot-mark");
    const p = s.pose;
    // an SVG element has no "hidden" property: the attribute itself
    if (!p || p.x_m === null || p.y_m === null) {
      mark.setAttribute("hidden", "");
      return;
    }
    mark.removeAttribute("hidden");
    const yaw = 90 - (p.heading_deg || 0); // heading clockwise from north -> yaw from east
    mark.setAttribute("transform", `translate(${p.x_m} ${p.y_m})`);
    $("body").setAttribute("transform", `rotate(${yaw})`);
    $("sigma").setAttribute("r", Math.max(0.05, 2 * (p.sigma_m || 0)));
    mark.dataset.x = p.x_m;
    mark.dataset.y = p.y_m;
    mark.dataset.t = s.t_s;
    if (!view.map) fit([[p.x_m - 5, p.y_m - 5], [p.x_m + 5, p.y_m + 5]]);
    const path = $("l-path");
    path.replaceChildren();
    if (s.path_enu_m && s.path_enu_m.length > 1) {
      el("polyline", { points: pts([[p.x_m, p.y_m], ...s.path_enu_m]) }, path);
    }
    const obs = $("l-obstacles");
    obs.replaceChildren();
    for (const o of s.obstacles || []) {
      if (isMappedTree(o)) continue; // a trunk of the map, already drawn as a tree
      el("circle", { cx: o.x_m, cy: o.y_m, r: Math.max(0.15, o.r_m), class: o.person ? "person" : "" }, obs);
    }
    const stops = $("l-stops");
    stops.replaceChildren();
    for (const st of s.stops || []) {
      if (st.x_m === null || st.x_m === undefined) continue;
      const c = el("circle", { cx: st.x_m, cy: st.y_m, r: 0.22 }, stops);
      el("title", {}, c).textContent = `${st.t_s.toFixed(1)} s: ${st.reason}`;
    }
  }

  // ------------------------------------------------------------------ log-in and start

  function showLogin(error) {
    $("login").hidden = false;
    $("app").hidden = true;
    $("logout").hidden = true;
    $("login-error").textContent = error || "";
    renderConn();
  }

  function showApp() {
    $("login").hidden = true;
    $("app").hidden = false;
    $("logout").hidden = false;
  }

  async function start() {
    try {
      const r = await fetch("config.json", { cache: "no-store" });
      view.cfg = await r.json();
    } catch (e) {
      showLogin(`Cannot read the page's configuration: ${e}`);
      return;
    }
    view.robot = view.cfg.robot_id;
    view.topics = topicsOf(view.robot);
    $("robot").textContent = view.robot;
    document.title = `${view.robot} · mower-ctl`;
    $("login-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      connect($("user").value.trim(), $("password").value);
    });
    $("logout").addEventListener("click", () => {
      sessionStorage.removeItem(KEY);
      if (view.client) view.client.end(true);
      view.client = null;
      view.connected = false;
      view.user = "";
      showLogin("");
    });
    for (const b of document.querySelectorAll("button.cmd")) {
      b.addEventListener("click", () => {
        const w = b.dataset.cmd;
        if (view.controls && view.controls.confirm.includes(w)) ask(w);
        else send(w);
      });
    }
    setInterval(renderConn, 250);
    const saved = sessionStorage.getItem(KEY);
    if (saved) {
      const { user, password } = JSON.parse(saved);
      showApp();
      connect(user, password);
    } else showLogin("");
  }

  start();
})();
