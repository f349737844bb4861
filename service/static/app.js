// The live page: frames of a local video file or the webcam are drawn to a canvas, JPEG-encoded
// (canvas.toBlob) and sent over the service's websocket; each answer's horizon is overlaid live
// (raw thin, smoothed thick, calibrated dashed) with roll, pitch, the learnt mount and latency.
// Protocol: docs/service.md. No build step.
"use strict";

(() => {
  const RAW_COLOUR = "#ffc400";
  const SMOOTHED_COLOUR = "#33ff66";
  const CALIBRATED_COLOUR = "#ff4dd2";
  const WINDOW = 2; // frames sent but unanswered
  const JPEG_QUALITY = 0.8;
  const MAX_VIEW_WIDTH = 960;
  const RECONNECT_DELAY_MS = 500;
  const MAX_RECONNECTS = 5;
  const TIMING_FRAMES = 30; // the latency readout averages this many answered frames

  const $ = (id) => document.getElementById(id);
  const video = $("video");
  const view = $("view");
  const viewContext = view.getContext("2d");
  const encodeCanvas = document.createElement("canvas");
  const encodeContext = encodeCanvas.getContext("2d");

  // Everything the page knows about the current run; tests read it as window.horizonPage.
  const page = {
    running: false,
    connected: false,
    streamId: null,
    resumeToken: null,
    needsKey: false,
    sent: 0,
    answered: 0,
    dropped: 0,
    errors: 0,
    reconnects: 0,
    inFlight: new Map(), // seq -> time sent (ms)
    latest: null, // the last horizon message
    latencies: [],
    // Per answered frame: its round trip and the server's parts of it (see updateReadout).
    frameTimings: [],
    latencyParts: null,
    answerTimes: [],
    lastError: null,
  };
  window.horizonPage = page;

  let socket = null;
  let nextSeq = 0;
  let lastVideoTime = -1;
  let encoding = false;
  let failures = 0;

  function setStatus(text, isError = false) {
    const status = $("status");
    status.textContent = text;
    status.classList.toggle("error", isError);
  }

  // Relative to the page, so that the service also works behind a proxy under a path prefix.
  function streamUrl() {
    const url = new URL("v1/stream", location.href);
    url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
    url.search = "";
    url.hash = "";
    const key = $("api-key").value.trim();
    if (key) url.searchParams.set("token", key);
    return url.toString();
  }

  // -- websocket ----------------------------------------------------------------------------------
  function connect() {
    const ws = new WebSocket(streamUrl());
    ws.binaryType = "arraybuffer";
    socket = ws;
    ws.onopen = () => {
      const start = { type: "start", drop_policy: "latest" };
      if (page.streamId && page.resumeToken) {
        start.stream_id = page.streamId;
        start.resume_token = page.resumeToken;
      }
      ws.send(JSON.stringify(start));
    };
    ws.onmessage = (event) => {
      if (typeof event.data !== "string") return;
      handleMessage(JSON.parse(event.data));
    };
    ws.onclose = (event) => {
      if (socket !== ws) return;
      page.connected = false;
      page.inFlight.clear();
      socket = null;
      if (!page.running || page.needsKey || event.code === 1000) return;
      if (event.code === 1008) {
        setStatus(`The server closed the stream: ${event.reason || "policy violation"}.`, true);
        stopRun();
        return;
      }
      failures += 1;
      if (failures > MAX_RECONNECTS) {
        setStatus("Lost the connection to the server; giving up.", true);
        stopRun();
        return;
      }
      page.reconnects += 1;
      setStatus(`Connection lost (code ${event.code}); resuming…`);
      setTimeout(() => { if (page.running && !socket) connect(); }, RECONNECT_DELAY_MS);
    };
  }

  function handleMessage(message) {
    switch (message.type) {
      case "started":
        page.connected = true;
        failures = 0;
        page.streamId = message.stream_id;
        page.resumeToken = message.resume_token;
        $("model").textContent = message.model ? message.model.preset : "–";
        setStatus(`${message.resumed ? "Resumed" : "Streaming"} (stream ${message.stream_id}).`);
        break;
      case "horizon": {
        const roundTrip = settle(message.seq);
        if (roundTrip !== undefined) recordTimings(roundTrip, message);
        page.answered += 1;
        page.latest = message;
        page.answerTimes.push(performance.now());
        updateReadout();
        break;
      }
      case "dropped":
        settle(message.seq);
        page.dropped += 1;
        break;
      case "error":
        page.errors += 1;
        page.lastError = message;
        if (message.code === "unauthorized") {
          page.needsKey = true;
          setStatus("This server needs an API key: enter it above and start again.", true);
          $("api-key").focus();
          stopRun();
        } else {
          setStatus(`Server error ${message.code}: ${message.message}`, true);
        }
        break;
      case "stopped":
        setStatus(`Done: ${message.frames} frames, ${message.dropped} dropped.`);
        break;
      default:
        break;
    }
  }

  // Returns the frame's round trip in ms (from sending it to its answer), if it was in flight.
  function settle(seq) {
    const sentAt = page.inFlight.get(seq);
    if (sentAt === undefined) return undefined;
    page.inFlight.delete(seq);
    const roundTrip = performance.now() - sentAt;
    page.latencies.push(roundTrip);
    if (page.latencies.length > 60) page.latencies.shift();
    return roundTrip;
  }

  // The same frame's round trip and server parts, so that the readout's parts add up.
  function recordTimings(roundTrip, message) {
    const t = message.timings_ms || {};
    page.frameTimings.push({
      roundTrip,
      server: message.latency_ms,
      queued: t.queued || 0,
      decode: t.decode || 0,
      model: t.model || 0,
      answer: t.answer || 0,
    });
    if (page.frameTimings.length > TIMING_FRAMES) page.frameTimings.shift();
  }

  // Means over the last TIMING_FRAMES answered frames: means of parts add up to the mean whole.
  function meanTimings() {
    const n = page.frameTimings.length;
    if (!n) return null;
    const mean = (key) => page.frameTimings.reduce((sum, f) => sum + f[key], 0) / n;
    const roundTrip = mean("roundTrip");
    const server = mean("server");
    return {
      frames: n,
      roundTrip,
      server,
      transfer: roundTrip - server,
      queued: mean("queued"),
      decode: mean("decode"),
      model: mean("model"),
      answer: mean("answer"),
    };
  }

  // -- frames -------------------------------------------------------------------------------------
  function sendWidth() {
    const wanted = Number($("send-width").value);
    return wanted > 0 ? Math.min(wanted, video.videoWidth) : video.videoWidth;
  }

  // Send the frame on screen unless the window is full (a live view skips frames, never queues).
  function maybeSend(mediaTime) {
    if (!page.connected || encoding || page.inFlight.size >= WINDOW) return;
    if (video.readyState < 2 || mediaTime === lastVideoTime) return;
    lastVideoTime = mediaTime;
    const width = Math.round(sendWidth() / 2) * 2;
    const height = Math.round((width * video.videoHeight) / video.videoWidth / 2) * 2;
    if (encodeCanvas.width !== width || encodeCanvas.height !== height) {
      encodeCanvas.width = width;
      encodeCanvas.height = height;
    }
    encodeContext.drawImage(video, 0, 0, width, height);
    encoding = true;
    const timestamp = mediaTime;
    encodeCanvas.toBlob(
      (blob) => {
        encoding = false;
        if (!blob || !socket || socket.readyState !== WebSocket.OPEN || !page.connected) return;
        const seq = nextSeq++;
        socket.send(JSON.stringify({ type: "meta", seq, timestamp }));
        socket.send(blob);
        page.inFlight.set(seq, performance.now());
        page.sent += 1;
      },
      "image/jpeg",
      JPEG_QUALITY,
    );
  }

  function drawLine(line, imageSize, colour, width, dash = []) {
    const sx = view.width / imageSize[0];
    const sy = view.height / imageSize[1];
    viewContext.strokeStyle = colour;
    viewContext.lineWidth = width;
    viewContext.setLineDash(dash);
    viewContext.beginPath();
    viewContext.moveTo(line.left[0] * sx, line.left[1] * sy);
    viewContext.lineTo(line.right[0] * sx, line.right[1] * sy);
    viewContext.stroke();
    viewContext.setLineDash([]);
  }

  function draw() {
    if (video.readyState >= 2) {
      viewContext.drawImage(video, 0, 0, view.width, view.height);
    }
    const latest = page.latest;
    if (latest) {
      const scale = Math.max(1, view.height / 360);
      // Calibrated under the smoothed line and wider: where the two agree its dashes edge it.
      if (latest.calibrated) {
        const dash = [12 * scale, 8 * scale];
        drawLine(latest.calibrated, latest.image_size, CALIBRATED_COLOUR, 9 * scale, dash);
      }
      drawLine(latest.smoothed, latest.image_size, SMOOTHED_COLOUR, 5 * scale);
      drawLine(latest.horizon, latest.image_size, RAW_COLOUR, 1.5 * scale);
    }
  }

  const hasFrameCallback = "requestVideoFrameCallback" in HTMLVideoElement.prototype;

  function onVideoFrame(now, metadata) {
    if (!page.running) return;
    maybeSend(metadata.mediaTime);
    video.requestVideoFrameCallback(onVideoFrame);
  }

  function tick() {
    if (!page.running) return;
    draw();
    if (!hasFrameCallback) maybeSend(video.currentTime);
    if (video.ended && page.inFlight.size === 0 && !encoding) {
      finish();
      return;
    }
    requestAnimationFrame(tick);
  }

  // "calibrating: roll +1.20 ± 0.64°, pitch -0.80 ± 0.12° (57 frames)", or "off"; with edges on,
  // "; 23 edges" after the frames: the near-vertical segments this frame's measurement rested on;
  // with motion on, "; travel" or "; no travel": whether it went through the focus of expansion.
  function mountText(mount, edges, motion) {
    if (!mount) return "off";
    const deg = (v) => `${v >= 0 ? "+" : ""}${v.toFixed(2)}`;
    const given = (v) => v !== undefined && v !== null;
    const seen =
      (given(edges) ? `; ${edges} edges` : "") +
      (given(motion) ? (motion ? "; travel" : "; no travel") : "");
    return (
      `${mount.status}: roll ${deg(mount.roll_deg)} ± ${mount.roll_sd_deg.toFixed(2)}°, ` +
      `pitch ${deg(mount.pitch_deg)} ± ${mount.pitch_sd_deg.toFixed(2)}° ` +
      `(${mount.frames} frames${seen})`
    );
  }

  function updateReadout() {
    const m = page.latest;
    if (m) {
      $("roll").textContent = `${m.pose.roll_deg >= 0 ? "+" : ""}${m.pose.roll_deg.toFixed(2)}°`;
      $("pitch").textContent = `${m.pose.pitch_deg >= 0 ? "+" : ""}${m.pose.pitch_deg.toFixed(2)}°`;
      $("mount").textContent = mountText(m.mount, m.edges, m.motion);
    }
    const parts = meanTimings();
    page.latencyParts = parts;
    if (parts) {
      const ms = (v) => v.toFixed(0);
      $("latency").textContent =
        `${ms(parts.roundTrip)} ms = server ${ms(parts.server)} + network ${ms(parts.transfer)}`;
      $("server-parts").textContent =
        `queued ${ms(parts.queued)} + decode ${ms(parts.decode)} + model ${ms(parts.model)}` +
        ` + answer ${ms(parts.answer)} ms`;
    }
    const now = performance.now();
    page.answerTimes = page.answerTimes.filter((t) => now - t < 2000);
    $("rate").textContent = `${(page.answerTimes.length / 2).toFixed(1)} fps`;
    $("frames").textContent = `${page.answered}/${page.sent} (${page.dropped} dropped)`;
  }

  // -- runs ---------------------------------------------------------------------------------------
  function resetRun() {
    Object.assign(page, {
      connected: false, streamId: null, resumeToken: null, needsKey: false, sent: 0,
      answered: 0, dropped: 0, errors: 0, reconnects: 0, latest: null, lastError: null,
    });
    page.inFlight.clear();
    page.latencies = [];
    page.answerTimes = [];
    nextSeq = 0;
    lastVideoTime = -1;
    failures = 0;
  }

  function startRun() {
    closeSocket();
    resetRun();
    page.running = true;
    $("stop").disabled = false;
    setStatus("Connecting…");
    connect();
    requestAnimationFrame(tick);
    if (hasFrameCallback) video.requestVideoFrameCallback(onVideoFrame);
  }

  function finish() {
    if (socket && socket.readyState === WebSocket.OPEN) {
      socket.send(JSON.stringify({ type: "stop" }));
    }
    page.running = false;
    $("stop").disabled = true;
    draw();
  }

  function closeSocket() {
    if (!socket) return;
    const ws = socket;
    socket = null;
    if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "stop" }));
    setTimeout(() => ws.close(1000), 200);
  }

  // Stop sending; with stopMedia also pause the video and release the webcam.
  function stopRun(stopMedia = true) {
    page.running = false;
    $("stop").disabled = true;
    if (!stopMedia) return;
    closeSocket();
    if (video.srcObject) {
      video.srcObject.getTracks().forEach((track) => track.stop());
      video.srcObject = null;
    }
    video.pause();
  }

  function fitView() {
    const width = Math.min(MAX_VIEW_WIDTH, video.videoWidth);
    view.width = width;
    view.height = Math.round((width * video.videoHeight) / video.videoWidth);
  }

  async function playSource() {
    await new Promise((resolve) => {
      if (video.readyState >= 1) resolve();
      else video.addEventListener("loadedmetadata", resolve, { once: true });
    });
    fitView();
    await video.play();
    startRun();
  }

  $("file").addEventListener("change", async (event) => {
    const file = event.target.files[0];
    if (!file) return;
    stopRun();
    video.srcObject = null;
    video.src = URL.createObjectURL(file);
    try {
      await playSource();
    } catch (err) {
      setStatus(`Cannot play ${file.name}: ${err.message}`, true);
    }
  });

  $("webcam").addEventListener("click", async () => {
    stopRun();
    try {
      video.removeAttribute("src");
      video.srcObject = await navigator.mediaDevices.getUserMedia({ video: true, audio: false });
      await playSource();
    } catch (err) {
      setStatus(`No webcam: ${err.message}`, true);
    }
  });

  // After the server asked for a key: Enter in the key field starts the same video again.
  $("api-key").addEventListener("keydown", async (event) => {
    if (event.key !== "Enter" || page.running || !(video.src || video.srcObject)) return;
    video.currentTime = 0;
    try {
      await playSource();
    } catch (err) {
      setStatus(`Cannot play: ${err.message}`, true);
    }
  });

  $("stop").addEventListener("click", () => {
    stopRun();
    setStatus("Stopped.");
  });
})();
