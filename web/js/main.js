// The operator's page: wires the fleet, the video, the overlay, the charts
// and the keys to the ground station's API. All state lives in `state`;
// `window.clickbait` is a read-only view of it for the browser tests.

import { api, exportUrl, watchEvents } from './api.js';
import { drawChart, itbs, SERIES_COLORS } from './charts.js';
import { renderFleet, renderPushTargets } from './fleet.js';
import { bindKeys, renderHelp } from './keys.js';
import { linkState } from './link.js';
import { OverlayCanvas } from './overlay.js';
import { VideoLink } from './video.js';

const $ = (id) => document.getElementById(id);
const MESSAGE_SHOWN_MS = 4000;
const SUPERVISE_EVERY_MS = 250;
/** Video reconnects wait 1 s, doubling to 5 s while they fail. */
const RECONNECT_MS = [1000, 5000];
const KEPT = 200;

const state = {
  edges: [],
  selected: null,
  /** Per edge: `samples` [t s, rounds, clicks], `reports`, `clicks` {clickId, frameId, kind, version, undone}. */
  flights: new Map(),
  link: 'connecting',
  eventsOpen: false,
  hadVideo: false,
  connecting: false,
  connectStartedAt: 0,
  nextConnectAt: 0,
  reconnectDelay: RECONNECT_MS[0],
  reconnects: 0,
  lastClick: null,
  lastNegative: null,
  lastUndo: null,
  clickTimings: [],
  overlaysDrawn: 0,
  drawnOverlayFrameId: null,
  detectionsDrawn: 0,
  errors: [],
};
const startedAt = performance.now();

const videoElement = $('video');
const overlay = new OverlayCanvas($('overlay'), videoElement);
const video = new VideoLink(videoElement, () => render());

const selectedEdge = () => state.edges.find((e) => e.id === state.selected) ?? null;

function flight(id) {
  if (!state.flights.has(id)) state.flights.set(id, { samples: [], reports: [], clicks: [] });
  return state.flights.get(id);
}

function keep(list, item) {
  list.push(item);
  if (list.length > KEPT) list.shift();
}

// Messages: errors from the API (or the page) shown briefly, and kept for the tests.
let messageTimer = null;
function showMessage(text, kind = 'info') {
  const box = $('message');
  box.textContent = text;
  box.className = `message ${kind}`;
  box.hidden = false;
  clearTimeout(messageTimer);
  messageTimer = setTimeout(() => (box.hidden = true), MESSAGE_SHOWN_MS);
}

function showError(error, context) {
  const code = error.code ?? 'page';
  const text = `${context}: ${error.message ?? error}`;
  keep(state.errors, { at: performance.now(), code, status: error.status ?? 0, message: text });
  showMessage(text, 'error');
}

// The frame size boxes and clicks are in: the edge's, else the video's.
function frameSize() {
  const edge = selectedEdge();
  return [edge?.frame_width || videoElement.videoWidth, edge?.frame_height || videoElement.videoHeight];
}

function render() {
  const now = performance.now();
  const shown = video.shown;
  const [width, height] = frameSize();
  const drawn = overlay.draw(shown, width, height, [state.lastClick, state.lastNegative], now);
  for (const mark of drawn) mark.drawnAt ??= now;
  if (shown?.overlay) {
    state.overlaysDrawn += 1;
    state.drawnOverlayFrameId = shown.overlay.frame_id;
    state.detectionsDrawn = shown.overlay.detections?.length ?? 0;
  } else {
    state.drawnOverlayFrameId = null;
    state.detectionsDrawn = 0;
  }
}

// Selecting an edge opens its video; the supervisor keeps it open.
function select(id) {
  if (id === state.selected) return;
  state.selected = id;
  state.hadVideo = false;
  state.lastClick = null;
  state.lastNegative = null;
  state.reconnectDelay = RECONNECT_MS[0];
  state.nextConnectAt = 0;
  video.close();
  history.replaceState(null, '', id ? `#${id}` : '#');
  renderFleetPanel();
  renderCharts();
}

async function connectVideo(edge) {
  state.connecting = true;
  state.connectStartedAt = performance.now();
  if (state.hadVideo) state.reconnects += 1;
  try {
    await video.connect(edge.id);
  } catch (e) {
    showError(e, `video of ${edge.name || edge.id}`);
    state.nextConnectAt = performance.now() + state.reconnectDelay;
    state.reconnectDelay = Math.min(state.reconnectDelay * 2, RECONNECT_MS[1]);
  } finally {
    state.connecting = false;
  }
}

function supervise() {
  const edge = selectedEdge();
  const now = performance.now();
  if (!edge) {
    state.link = state.edges.length ? 'no edge selected' : 'no edges';
  } else {
    const since = now - Math.max(video.lastFrameAt, state.connectStartedAt);
    const { link, reconnect } = linkState({
      edgeLink: edge.link,
      videoState: video.state,
      sinceFrameMs: since,
      latencyMs: video.stats.captureToShownMs,
      hadVideo: state.hadVideo,
      pageFps: video.stats.fps,
      edgeFps: edge.fps ?? 0,
    });
    state.link = link;
    if (link === 'live' || link === 'lagging') {
      state.hadVideo = true;
      state.reconnectDelay = RECONNECT_MS[0];
    }
    // The station lost the edge: this video is gone too; it reopens when the link is back.
    if (edge.link === 'lost' && video.state !== 'idle') video.close();
    if (reconnect && !state.connecting && now >= state.nextConnectAt) connectVideo(edge);
  }
  renderHeader();
}

function renderHeader() {
  const edge = selectedEdge();
  const badge = $('link');
  badge.textContent = state.link;
  badge.className = `badge link-${state.link.replace(/ /g, '-')}`;
  const s = video.stats;
  const ms = (v) => (v == null ? '–' : `${Math.round(v)} ms`);
  $('latency').textContent = `latency ${ms(s.captureToShownMs)} capture→screen · jitter buffer ${ms(s.jitterBufferMs)}`;
  $('fps').textContent = `${s.fps.toFixed(1)} fps`;
  $('edge-title').textContent = edge ? edge.name || edge.id : 'no edge';
  $('model').textContent = edge ? `model v${edge.model_version ?? '?'}` : '';
  const paused = edge?.training_paused;
  $('training').textContent = edge ? `${(edge.state ?? '').toLowerCase()}${paused ? ' · training paused' : ''}` : '';
  $('pause').textContent = paused ? 'resume (p)' : 'pause (p)';
  $('events').hidden = state.eventsOpen;
}

function renderFleetPanel() {
  renderFleet($('fleet'), state.edges, state.selected, {
    onSelect: select,
    onRemove: (id) => command(() => api.removeEdge(id), `remove ${id}`),
  });
  renderPushTargets($('push-to'), state.edges, state.selected);
  $('push').disabled = !state.selected || $('push-to').options.length === 0;
}

let chartsQueued = false;
function renderCharts() {
  if (chartsQueued) return;
  chartsQueued = true;
  requestAnimationFrame(() => {
    chartsQueued = false;
    const f = flight(state.selected ?? '');
    const clicks = f.clicks.filter((c) => c.kind === 'click');
    const markers = clicks.map((c) => ({ x: c.version, color: c.undone ? '#666c7a' : SERIES_COLORS.click }));
    drawChart($('chart-progress'), {
      title: 'rounds and clicks',
      xLabel: 's',
      yMin: 0,
      series: [
        { label: 'rounds', color: SERIES_COLORS.rounds, points: f.samples.map(([t, r]) => [t, r]) },
        { label: 'clicks', color: SERIES_COLORS.clicks, points: f.samples.map(([t, , c]) => [t, c]), step: true },
      ],
    });
    drawChart($('chart-loss'), {
      title: 'loss per round',
      xLabel: 'model version',
      yMin: 0,
      series: [
        {
          label: 'loss',
          color: SERIES_COLORS.loss,
          points: f.reports.filter((r) => r.round > 0 && !r.error).map((r) => [r.model_version, r.loss]),
        },
      ],
      markers,
    });
    const ap = f.reports.filter((r) => r.ap != null).map((r) => [r.model_version, r.ap]);
    const worth = itbs(clicks.map((c) => ({ round: c.version })), ap);
    drawChart($('chart-ap'), {
      title: 'AP (test folder) · ITB per click',
      xLabel: 'model version',
      yMin: 0,
      series: [{ label: 'AP', color: SERIES_COLORS.ap, points: ap }],
      markers: markers.map((m, i) => ({
        ...m,
        label: worth[i] == null ? '' : `${worth[i] >= 0 ? '+' : ''}${worth[i].toFixed(3)}`,
      })),
      empty: 'no AP yet (it needs a test folder: --test)',
    });
  });
}

// Events from the station: the fleet, training reports, acknowledged clicks.
function onEvent(message) {
  if (message.type === 'fleet' && Array.isArray(message.edges)) {
    onFleet(message.edges);
  } else if (message.type === 'report') {
    keep(flight(message.edge).reports, message);
    if (message.edge === state.selected) renderCharts();
  } else if (message.type === 'click') {
    const clicks = flight(message.edge).clicks;
    if (message.kind === 'undo') {
      const undone = clicks.find((c) => c.clickId === message.click_id);
      if (undone) undone.undone = true;
    } else {
      const edge = state.edges.find((e) => e.id === message.edge);
      keep(clicks, {
        clickId: message.click_id,
        frameId: message.frame_id,
        kind: message.kind,
        version: edge?.model_version ?? 0,
        undone: false,
      });
    }
    if (message.edge === state.selected) renderCharts();
  }
}

let hashChecked = false;
function onFleet(edges) {
  state.edges = edges;
  const t = (performance.now() - startedAt) / 1000;
  for (const edge of edges) keep(flight(edge.id).samples, [t, edge.rounds ?? 0, edge.clicks ?? 0]);
  if (!hashChecked) {
    hashChecked = true;
    const wanted = decodeURIComponent(location.hash.slice(1));
    if (wanted && edges.some((e) => e.id === wanted)) select(wanted);
    else if (wanted) showError({ code: 'not_found', message: `no edge "${wanted}" in the fleet` }, 'address');
  }
  if (!selectedEdge()) select(edges[0]?.id ?? null);
  renderFleetPanel();
  renderCharts();
  renderHeader();
}

// Operator commands.
async function command(call, what) {
  try {
    return await call();
  } catch (e) {
    showError(e, what);
    return null;
  }
}

function onEdge(what, call) {
  const edge = selectedEdge();
  if (!edge) {
    showError({ code: 'page', message: 'no edge selected' }, what);
    return Promise.resolve(null);
  }
  return command(() => call(edge), what);
}

async function sendClick(event, negative) {
  const [width, height] = frameSize();
  const what = negative ? 'negative click' : 'click';
  const point = width && height ? overlay.toFrame(event, width, height) : null;
  const frameId = video.shown?.frameId;
  if (!point) return showError({ code: 'page', message: 'outside the video frame, nothing sent' }, what);
  if (frameId == null) return showError({ code: 'page', message: 'no frame on screen yet, nothing sent' }, what);
  const mark = { negative, x: point.x, y: point.y, frameId, sentAt: performance.now(), ackAt: null, drawnAt: null, box: null, clickId: null };
  const reply = await onEdge(what, (edge) =>
    (negative ? api.negative : api.click)(edge.id, frameId, point.x, point.y),
  );
  if (!reply) return;
  mark.ackAt = performance.now();
  mark.clickId = reply.click_id;
  mark.box = (negative ? reply.region : reply.box) ?? null;
  mark.reply = reply;
  if (negative) state.lastNegative = mark;
  else state.lastClick = mark;
  keep(state.clickTimings, mark);
  requestAnimationFrame(render);
}

const actions = {
  stop: () => onEdge('stop tracking', (edge) => api.stop(edge.id)),
  pause: () =>
    onEdge('pause / resume', (edge) => (edge.training_paused ? api.resume(edge.id) : api.pause(edge.id))).then(
      (reply) => reply && showMessage(reply.paused ? 'training paused' : 'training resumed'),
    ),
  undo: () =>
    onEdge('undo', (edge) => api.undo(edge.id)).then((reply) => {
      if (!reply) return;
      state.lastUndo = reply;
      if (state.lastClick?.clickId === reply.undone_click_id) state.lastClick = null;
      if (state.lastNegative?.clickId === reply.undone_click_id) state.lastNegative = null;
      showMessage(`click ${reply.undone_click_id} undone · model v${reply.model_version}`);
      requestAnimationFrame(render);
    }),
  reset: () => {
    const edge = selectedEdge();
    if (!edge || !confirm(`Reset ${edge.name || edge.id}'s model to its starting weights?`)) return;
    onEdge('reset', (e) => api.reset(e.id)).then((reply) => reply && showMessage('model reset'));
  },
  help: () => ($('help').hidden = !$('help').hidden),
  closeHelp: () => ($('help').hidden = true),
};

function wire() {
  const surface = $('overlay');
  surface.addEventListener('click', (event) => sendClick(event, event.shiftKey));
  surface.addEventListener('contextmenu', (event) => {
    event.preventDefault();
    sendClick(event, true);
  });
  bindKeys(actions);
  for (const [id, action] of [['stop', 'stop'], ['pause', 'pause'], ['undo', 'undo'], ['reset', 'reset'], ['help-button', 'help']]) {
    $(id).addEventListener('click', () => actions[action]());
  }
  $('help').addEventListener('click', actions.closeHelp);
  renderHelp($('help-body'));
  $('add-edge').addEventListener('submit', async (event) => {
    event.preventDefault();
    const url = $('add-url').value.trim();
    const added = await command(() => api.addEdge(url), `add ${url}`);
    if (added) {
      $('add-url').value = '';
      showMessage(`added ${added.id} (${added.url})`);
    }
  });
  $('push').addEventListener('click', async () => {
    const to = $('push-to').value;
    const reply = await onEdge(`push to ${to}`, (edge) => api.push(edge.id, to));
    if (reply) showMessage(`pushed model v${reply.model_version} (${reply.rounds} rounds) to ${to}`);
  });
  for (const link of document.querySelectorAll('a[data-export]')) link.href = exportUrl(link.dataset.export);
  window.addEventListener('resize', () => {
    render();
    renderCharts();
  });
}

function exposeForTests() {
  const copy = (v) => (v == null ? v : JSON.parse(JSON.stringify(v)));
  const timing = (m) => m && { clickId: m.clickId, frameId: m.frameId, x: m.x, y: m.y, sentAt: m.sentAt, ackAt: m.ackAt, drawnAt: m.drawnAt, box: copy(m.box), reply: copy(m.reply) };
  const view = {
    get selected() { return state.selected; },
    get edges() { return copy(state.edges); },
    get link() { return state.link; },
    get eventsOpen() { return state.eventsOpen; },
    get videoState() { return video.state; },
    get reconnects() { return state.reconnects; },
    get shownFrameId() { return video.shown?.frameId ?? null; },
    get overlayFrameId() { return state.drawnOverlayFrameId; },
    get framesDecoded() { return video.stats.framesDecoded; },
    get framesPresented() { return video.stats.framesPresented; },
    get fps() { return video.stats.fps; },
    get frameMatch() {
      const s = video.stats;
      return { withOverlay: s.framesWithOverlay, withoutOverlay: s.framesWithoutOverlay, late: s.overlaysLate };
    },
    get latency() {
      const s = video.stats;
      return { captureToShownMs: s.captureToShownMs, jitterBufferMs: s.jitterBufferMs, overlayLeadMs: s.overlayLeadMs };
    },
    get overlaysReceived() { return video.stats.overlaysReceived; },
    get overlaysDrawn() { return state.overlaysDrawn; },
    get detectionsDrawn() { return state.detectionsDrawn; },
    get tracker() { return copy(video.shown?.overlay?.tracker ?? null); },
    get detections() { return copy(video.shown?.overlay?.detections ?? []); },
    get lastUndo() { return copy(state.lastUndo); },
    get lastClick() { return timing(state.lastClick); },
    get lastNegative() { return timing(state.lastNegative); },
    get clickTimings() { return state.clickTimings.map(timing); },
    get errors() { return copy(state.errors); },
    get flight() { return copy(state.flights.get(state.selected) ?? null); },
    /** The frame's rectangle on the page (CSS pixels) and its size in frame pixels, to aim clicks. */
    get frameRect() {
      const [width, height] = frameSize();
      if (!width || !height) return null;
      const bounds = videoElement.getBoundingClientRect();
      const r = overlay.frameRect(width, height);
      return { left: bounds.left + r.left, top: bounds.top + r.top, scale: r.scale, width, height };
    },
  };
  Object.defineProperty(window, 'clickbait', { value: Object.freeze(view), writable: false });
}

wire();
exposeForTests();
watchEvents(onEvent, (open) => {
  state.eventsOpen = open;
  renderHeader();
});
command(() => api.fleet(), 'fleet').then((reply) => reply && onFleet(reply.edges));
setInterval(supervise, SUPERVISE_EVERY_MS);
supervise();
