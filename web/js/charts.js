// Live charts, drawn by hand on canvases: rounds and clicks over time, loss
// per round, AP per round, with every click marked where it happened and,
// on the AP curve, what it was worth (its ITB).

const AXIS = '#8a93a6';
const GRID = 'rgba(138, 147, 166, 0.18)';
export const SERIES_COLORS = { rounds: '#27d3f5', clicks: '#4cff7a', loss: '#ffb020', ap: '#c58bff', click: '#4cff7a' };

/**
 * The ITB of each click: AP after the click's rounds (the last AP measured
 * before the next click, or the latest) minus AP before it (the last one
 * measured at or before the click's round). `clicks` are `{round}` in time
 * order, `ap` are `[round, ap]` points in round order; null where either AP
 * is not known yet.
 */
export function itbs(clicks, ap) {
  return clicks.map((click, i) => {
    const next = clicks[i + 1]?.round ?? Infinity;
    const before = ap.filter(([round]) => round <= click.round).at(-1);
    const after = ap.filter(([round]) => round > click.round && round < next).at(-1);
    return before && after ? after[1] - before[1] : null;
  });
}

/**
 * Draws one chart. `series`: `{label, color, points: [[x, y]...], step}`;
 * `markers`: `{x, label, color}` vertical lines; `empty`: what to say
 * without points.
 */
export function drawChart(canvas, { title, xLabel, series, markers = [], yMin, yMax, empty }) {
  const ratio = window.devicePixelRatio || 1;
  const width = canvas.clientWidth;
  const height = canvas.clientHeight;
  if (canvas.width !== Math.round(width * ratio)) canvas.width = Math.round(width * ratio);
  if (canvas.height !== Math.round(height * ratio)) canvas.height = Math.round(height * ratio);
  const ctx = canvas.getContext('2d');
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, width, height);
  ctx.font = '11px system-ui, sans-serif';
  ctx.fillStyle = '#d6dae3';
  ctx.textBaseline = 'top';
  ctx.fillText(title, 6, 4);

  const points = series.flatMap((s) => s.points);
  const plot = { left: 38, top: 20, right: width - 8, bottom: height - 18 };
  if (points.length === 0) {
    ctx.fillStyle = AXIS;
    ctx.fillText(empty ?? 'no data yet', plot.left, (plot.top + plot.bottom) / 2);
    return;
  }
  const xs = points.map((p) => p[0]).concat(markers.map((m) => m.x));
  const ys = points.map((p) => p[1]);
  let [x0, x1] = [Math.min(...xs), Math.max(...xs)];
  let [y0, y1] = [yMin ?? Math.min(...ys), yMax ?? Math.max(...ys)];
  if (x1 === x0) x1 = x0 + 1;
  if (y1 === y0) y1 = y0 + 1;
  const px = (x) => plot.left + ((x - x0) / (x1 - x0)) * (plot.right - plot.left);
  const py = (y) => plot.bottom - ((y - y0) / (y1 - y0)) * (plot.bottom - plot.top);

  ctx.strokeStyle = GRID;
  ctx.fillStyle = AXIS;
  ctx.lineWidth = 1;
  ctx.textBaseline = 'middle';
  for (const y of ticks(y0, y1, 3)) {
    ctx.beginPath();
    ctx.moveTo(plot.left, py(y));
    ctx.lineTo(plot.right, py(y));
    ctx.stroke();
    ctx.fillText(format(y), 2, py(y));
  }
  ctx.textBaseline = 'top';
  // The axis's name sits at its right end, where no tick label may go.
  for (const x of ticks(x0, x1, 4)) {
    if (px(x) < plot.right - 40) ctx.fillText(format(x), px(x) - 6, plot.bottom + 4);
  }
  ctx.fillText(xLabel, plot.right - ctx.measureText(xLabel).width, plot.bottom + 4);

  for (const m of markers) {
    ctx.strokeStyle = m.color;
    ctx.setLineDash([3, 3]);
    ctx.beginPath();
    ctx.moveTo(px(m.x), plot.top);
    ctx.lineTo(px(m.x), plot.bottom);
    ctx.stroke();
    ctx.setLineDash([]);
    if (m.label) {
      ctx.fillStyle = m.color;
      ctx.fillText(m.label, px(m.x) + 2, plot.top);
    }
  }

  let legend = plot.right;
  for (const s of series) {
    ctx.strokeStyle = s.color;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    s.points.forEach(([x, y], i) => {
      if (i === 0) ctx.moveTo(px(x), py(y));
      else {
        if (s.step) ctx.lineTo(px(x), py(s.points[i - 1][1]));
        ctx.lineTo(px(x), py(y));
      }
    });
    ctx.stroke();
    if (s.points.length === 1) {
      ctx.fillStyle = s.color;
      ctx.fillRect(px(s.points[0][0]) - 2, py(s.points[0][1]) - 2, 4, 4);
    }
    const text = `${s.label} ${format(s.points.at(-1)?.[1] ?? 0)}`;
    legend -= ctx.measureText(text).width + 10;
    ctx.fillStyle = s.color;
    ctx.fillText(text, legend, 4);
  }
}

function ticks(lo, hi, count) {
  const step = niceStep((hi - lo) / count);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(v);
  return out;
}

function niceStep(raw) {
  const power = 10 ** Math.floor(Math.log10(raw));
  const scaled = raw / power;
  return (scaled <= 1 ? 1 : scaled <= 2 ? 2 : scaled <= 5 ? 5 : 10) * power;
}

function format(v) {
  if (Number.isInteger(v)) return String(v);
  return Math.abs(v) >= 10 ? v.toFixed(0) : v.toFixed(2);
}
