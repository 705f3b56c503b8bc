// The ground station's HTTP API and its events socket, as
// docs/reference/ground-api.md gives them. Every failure becomes an
// ApiError carrying the station's `code` and its sentence for a person.

/** An error answer of the API (or no answer at all: status 0). */
export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

async function request(method, path, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers['content-type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch (e) {
    throw new ApiError(0, 'unreachable', `ground station unreachable (${e.message})`);
  }
  if (response.status === 204) return null;
  const text = await response.text();
  let json = null;
  try {
    json = text ? JSON.parse(text) : null;
  } catch {
    // Not JSON: the status line and the text say what went wrong.
  }
  if (!response.ok) {
    throw new ApiError(
      response.status,
      json?.code ?? `http_${response.status}`,
      json?.error ?? (text || response.statusText),
    );
  }
  return json;
}

const edge = (id, action) => `/api/edges/${encodeURIComponent(id)}${action ? `/${action}` : ''}`;

/** One function per route. */
export const api = {
  fleet: () => request('GET', '/api/fleet'),
  addEdge: (url) => request('POST', '/api/edges', { url }),
  removeEdge: (id) => request('DELETE', edge(id)),
  offer: (id, sdp) => request('POST', edge(id, 'offer'), { sdp }),
  click: (id, frameId, x, y) => request('POST', edge(id, 'click'), { frame_id: frameId, x, y }),
  negative: (id, frameId, x, y) => request('POST', edge(id, 'negative'), { frame_id: frameId, x, y }),
  undo: (id) => request('POST', edge(id, 'undo'), {}),
  stop: (id) => request('POST', edge(id, 'stop'), {}),
  pause: (id) => request('POST', edge(id, 'pause'), {}),
  resume: (id) => request('POST', edge(id, 'resume'), {}),
  reset: (id) => request('POST', edge(id, 'reset'), {}),
  push: (from, to) => request('POST', edge(from, 'push'), { to }),
};

/** Where the browser downloads a flight's labels as a zip. */
export const exportUrl = (format) => `/api/export?format=${encodeURIComponent(format)}`;

/**
 * Keeps the `/api/events` WebSocket open: each JSON message goes to
 * `onMessage`, `onOpen(bool)` says whether the socket is up. A closed socket
 * is reopened after 0.5 s, doubling to 5 s, like the station's edge links.
 */
export function watchEvents(onMessage, onOpen) {
  let delay = 500;
  const open = () => {
    const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
    const socket = new WebSocket(`${scheme}://${location.host}/api/events`);
    socket.onopen = () => {
      delay = 500;
      onOpen(true);
    };
    socket.onmessage = (event) => {
      let message;
      try {
        message = JSON.parse(event.data);
      } catch {
        return; // The station sends JSON only; anything else is not for us.
      }
      onMessage(message);
    };
    socket.onclose = () => {
      onOpen(false);
      setTimeout(open, delay);
      delay = Math.min(delay * 2, 5000);
    };
  };
  open();
}
