// The canvas over the video: where the frame lies in the element (the video
// keeps its aspect ratio), CSS pixels <-> frame pixels, and what is drawn on
// the frame shown: the detector's boxes with scores, the tracker's box and
// state, the last click and its box.

const COLORS = {
  detection: '#ffb020',
  tracker: '#27d3f5',
  click: '#4cff7a',
  negative: '#ff4d5e',
  text: '#ffffff',
};
/** How long the last click and its box stay on the video. */
export const CLICK_SHOWN_MS = 2500;

export class OverlayCanvas {
  constructor(canvas, video) {
    this.canvas = canvas;
    this.video = video;
    this.ctx = canvas.getContext('2d');
  }

  /** The frame's rectangle inside the element, CSS pixels relative to it. */
  frameRect(frameWidth, frameHeight) {
    const { clientWidth: w, clientHeight: h } = this.video;
    const scale = Math.min(w / frameWidth, h / frameHeight);
    const width = frameWidth * scale;
    const height = frameHeight * scale;
    return { left: (w - width) / 2, top: (h - height) / 2, width, height, scale };
  }

  /**
   * A pointer event's position in frame pixels, or null when it is outside
   * the frame (on the letterbox bars).
   */
  toFrame(event, frameWidth, frameHeight) {
    const bounds = this.video.getBoundingClientRect();
    const rect = this.frameRect(frameWidth, frameHeight);
    const x = (event.clientX - bounds.left - rect.left) / rect.scale;
    const y = (event.clientY - bounds.top - rect.top) / rect.scale;
    if (!(x >= 0 && y >= 0 && x < frameWidth && y < frameHeight)) return null;
    return { x, y };
  }

  /**
   * Draws `shown` (a ShownFrame or null) and the last clicks over a frame of
   * `frameWidth` x `frameHeight`. Returns which of `marks` it drew.
   */
  draw(shown, frameWidth, frameHeight, marks, now) {
    const { canvas, ctx } = this;
    const ratio = window.devicePixelRatio || 1;
    const cssWidth = this.video.clientWidth;
    const cssHeight = this.video.clientHeight;
    if (canvas.width !== Math.round(cssWidth * ratio) || canvas.height !== Math.round(cssHeight * ratio)) {
      canvas.width = Math.round(cssWidth * ratio);
      canvas.height = Math.round(cssHeight * ratio);
    }
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    if (!frameWidth || !frameHeight) return [];
    const rect = this.frameRect(frameWidth, frameHeight);
    // Frame pixels from here on; line widths and fonts divided back to CSS pixels.
    const unit = 1 / rect.scale;
    ctx.setTransform(ratio * rect.scale, 0, 0, ratio * rect.scale, ratio * rect.left, ratio * rect.top);
    ctx.font = `${13 * unit}px system-ui, sans-serif`;
    ctx.textBaseline = 'bottom';

    const overlay = shown?.overlay;
    for (const d of overlay?.detections ?? []) {
      box(ctx, d, COLORS.detection, 2 * unit);
      label(ctx, d.x, d.y, d.score.toFixed(2), COLORS.detection, unit);
    }
    const tracker = overlay?.tracker;
    if (tracker?.bbox) {
      box(ctx, tracker.bbox, COLORS.tracker, 2.5 * unit, [6 * unit, 4 * unit]);
      label(ctx, tracker.bbox.x, tracker.bbox.y + tracker.bbox.h + 18 * unit, tracker.state, COLORS.tracker, unit);
    }
    const drawn = [];
    for (const mark of marks) {
      if (!mark || now - mark.sentAt > CLICK_SHOWN_MS) continue;
      const color = mark.negative ? COLORS.negative : COLORS.click;
      cross(ctx, mark.x, mark.y, color, unit, mark.negative);
      if (mark.box) {
        box(ctx, mark.box, color, 2 * unit, [3 * unit, 3 * unit]);
        label(ctx, mark.box.x + mark.box.w, mark.box.y, mark.negative ? 'not this' : `click ${mark.clickId}`, color, unit, true);
        drawn.push(mark);
      }
    }
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.font = '12px system-ui, sans-serif';
    const frameText = shown?.frameId == null ? 'frame ?' : `frame ${shown.frameId}`;
    const trackerText = tracker ? ` · tracker ${tracker.state}` : '';
    const missing = shown && !overlay ? ' · no overlay for this frame' : '';
    label(ctx, rect.left + 6, rect.top + 20, frameText + trackerText + missing, COLORS.text, 1);
    return drawn;
  }
}

function box(ctx, b, color, width, dash = []) {
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.setLineDash(dash);
  ctx.strokeRect(b.x, b.y, b.w, b.h);
  ctx.setLineDash([]);
}

function cross(ctx, x, y, color, unit, diagonal) {
  const r = 7 * unit;
  ctx.strokeStyle = color;
  ctx.lineWidth = 2 * unit;
  ctx.beginPath();
  if (diagonal) {
    ctx.moveTo(x - r, y - r); ctx.lineTo(x + r, y + r);
    ctx.moveTo(x + r, y - r); ctx.lineTo(x - r, y + r);
  } else {
    ctx.moveTo(x - r, y); ctx.lineTo(x + r, y);
    ctx.moveTo(x, y - r); ctx.lineTo(x, y + r);
  }
  ctx.stroke();
}

// Text on a dark plate so it reads over any terrain.
function label(ctx, x, y, text, color, unit, alignRight = false) {
  const pad = 3 * unit;
  const width = ctx.measureText(text).width + 2 * pad;
  const height = 16 * unit;
  const left = alignRight ? x - width : x;
  ctx.fillStyle = 'rgba(0, 0, 0, 0.6)';
  ctx.fillRect(left, y - height, width, height);
  ctx.fillStyle = color;
  ctx.fillText(text, left + pad, y - 2 * unit);
}
