// One edge's live video over WebRTC: the offer relayed by the ground
// station (non-trickle: ICE gathered first), the edge's overlay data
// channel, and which frame is on screen.
//
// Matching overlays to frames: the video packets of a frame carry the RTP
// timestamp of its capture time and its overlay message carries the same
// value with the frame id, so the frame on screen
// (`requestVideoFrameCallback`'s `rtpTimestamp`) finds its overlay, and
// with it its frame id, by RTP timestamp.

import { api } from './api.js';

/** Overlays kept by RTP timestamp: 4 s at 30 fps. One arrives just before its frame. */
const OVERLAYS_KEPT = 120;
/** Longest wait for the browser's ICE candidates before the offer goes anyway. */
const ICE_GATHERING_MS = 3000;
const STATS_EVERY_MS = 500;

/** What a frame presented on screen was. */
export class ShownFrame {
  constructor(frameId, rtpTimestamp, overlay) {
    this.frameId = frameId;
    this.rtpTimestamp = rtpTimestamp;
    /** The overlay of this very frame, or null when none arrived (yet). */
    this.overlay = overlay;
  }
}

/** The video of the edge last `connect`ed, drawn into `video`. */
export class VideoLink {
  /**
   * `onFrame(ShownFrame)` runs for every frame presented, and again when
   * the overlay of the frame on screen arrives after it.
   */
  constructor(video, onFrame) {
    this.video = video;
    this.onFrame = onFrame;
    this.pc = null;
    this.generation = 0;
    /** 'idle' | 'connecting' | 'connected' | 'failed' */
    this.state = 'idle';
    this.overlays = new Map();
    this.newest = null;
    this.shown = null;
    this.presentations = [];
    this.lastFrameAt = 0;
    this.stats = freshStats();
    this.statsTimer = null;
    const tick = (now, meta) => {
      this.#presented(now, meta);
      video.requestVideoFrameCallback(tick);
    };
    video.requestVideoFrameCallback(tick);
  }

  /** Opens the video of edge `edgeId`, closing the one before. Throws ApiError. */
  async connect(edgeId) {
    this.close();
    const generation = this.generation;
    const pc = new RTCPeerConnection();
    this.pc = pc;
    this.state = 'connecting';
    pc.addTransceiver('video', { direction: 'recvonly' });
    const channel = pc.createDataChannel('overlay');
    channel.onmessage = (event) => generation === this.generation && this.#overlay(event.data);
    pc.ontrack = (event) => {
      if (generation !== this.generation) return;
      this.video.srcObject = event.streams[0] ?? new MediaStream([event.track]);
      this.video.play().catch(() => {});
    };
    pc.onconnectionstatechange = () => {
      if (generation !== this.generation) return;
      const s = pc.connectionState;
      if (s === 'connected') this.state = 'connected';
      if (s === 'failed' || s === 'closed' || s === 'disconnected') this.state = 'failed';
    };
    try {
      await pc.setLocalDescription(await pc.createOffer());
      await iceGathered(pc);
      const answer = await api.offer(edgeId, pc.localDescription.sdp);
      if (generation !== this.generation) return;
      await pc.setRemoteDescription({ type: 'answer', sdp: answer.sdp });
    } catch (e) {
      if (generation === this.generation) this.state = 'failed';
      throw e;
    }
    this.statsTimer = setInterval(() => this.#poll(pc, generation), STATS_EVERY_MS);
  }

  /** Stops the video; its last picture stays on screen, but no frame counts as shown. */
  close() {
    this.generation += 1;
    this.shown = null;
    clearInterval(this.statsTimer);
    this.pc?.close();
    this.pc = null;
    this.state = 'idle';
    this.overlays.clear();
    this.newest = null;
    this.presentations = [];
    this.stats = freshStats();
  }

  #overlay(data) {
    let message;
    try {
      message = JSON.parse(data);
    } catch {
      this.stats.overlaysMalformed += 1;
      return;
    }
    if (!Number.isInteger(message?.frame_id) || !Number.isInteger(message?.rtp_timestamp)) {
      this.stats.overlaysMalformed += 1;
      return;
    }
    message.arrivedAt = performance.now();
    this.stats.overlaysReceived += 1;
    this.overlays.set(message.rtp_timestamp, message);
    this.newest = message;
    if (this.overlays.size > OVERLAYS_KEPT) {
      this.overlays.delete(this.overlays.keys().next().value);
    }
    if (this.shown && !this.shown.overlay && this.shown.rtpTimestamp === message.rtp_timestamp) {
      this.stats.overlaysLate += 1;
      this.shown = new ShownFrame(message.frame_id, message.rtp_timestamp, message);
      this.onFrame(this.shown);
    }
  }

  #presented(now, meta) {
    this.lastFrameAt = now;
    this.presentations.push(now);
    while (this.presentations.length > 2 && now - this.presentations[0] > 1000) this.presentations.shift();
    const span = now - this.presentations[0];
    this.stats.fps = span > 0 ? ((this.presentations.length - 1) * 1000) / span : 0;
    this.stats.framesPresented += 1;
    const rtp = meta.rtpTimestamp;
    if (rtp === undefined) return;
    const overlay = this.overlays.get(rtp) ?? null;
    const frameId = overlay?.frame_id ?? null;
    if (overlay) {
      this.stats.framesWithOverlay += 1;
      // Same clock on loopback (or an NTP-synced edge): capture -> on screen.
      this.stats.captureToShownMs = performance.timeOrigin + meta.expectedDisplayTime - overlay.captured_ms;
      this.stats.overlayLeadMs = meta.presentationTime - overlay.arrivedAt;
    } else {
      this.stats.framesWithoutOverlay += 1;
    }
    this.shown = new ShownFrame(frameId, rtp, overlay);
    this.onFrame(this.shown);
  }

  async #poll(pc, generation) {
    let report;
    try {
      report = await pc.getStats();
    } catch {
      return;
    }
    if (generation !== this.generation) return;
    report.forEach((s) => {
      if (s.type !== 'inbound-rtp' || s.kind !== 'video') return;
      const before = this.stats.rtp;
      if (before && s.jitterBufferEmittedCount > before.jitterBufferEmittedCount) {
        this.stats.jitterBufferMs =
          (1000 * (s.jitterBufferDelay - before.jitterBufferDelay)) /
          (s.jitterBufferEmittedCount - before.jitterBufferEmittedCount);
      }
      this.stats.rtp = {
        jitterBufferDelay: s.jitterBufferDelay ?? 0,
        jitterBufferEmittedCount: s.jitterBufferEmittedCount ?? 0,
      };
      this.stats.framesDecoded = s.framesDecoded ?? 0;
      this.stats.framesDropped = s.framesDropped ?? 0;
      this.stats.packetsLost = s.packetsLost ?? 0;
    });
  }
}

function freshStats() {
  return {
    framesDecoded: 0,
    framesDropped: 0,
    packetsLost: 0,
    framesPresented: 0,
    framesWithOverlay: 0,
    framesWithoutOverlay: 0,
    overlaysReceived: 0,
    overlaysLate: 0,
    overlaysMalformed: 0,
    fps: 0,
    captureToShownMs: null,
    overlayLeadMs: null,
    jitterBufferMs: null,
    rtp: null,
  };
}

/** Resolves once the browser has all its ICE candidates (or after ICE_GATHERING_MS). */
function iceGathered(pc) {
  if (pc.iceGatheringState === 'complete') return Promise.resolve();
  return new Promise((resolve) => {
    const done = () => {
      if (pc.iceGatheringState !== 'complete') return;
      pc.removeEventListener('icegatheringstatechange', done);
      clearTimeout(timer);
      resolve();
    };
    const timer = setTimeout(resolve, ICE_GATHERING_MS);
    pc.addEventListener('icegatheringstatechange', done);
  });
}
