// The link state shown to the operator, from the ground station's link to
// the edge and from the video itself, and when the page should reconnect.

/** No new frame for this long: lagging. */
export const LAGGING_MS = 500;
/** No new frame for this long (or none since connecting): lost, reconnect. */
export const LOST_MS = 3000;
/** Capture -> screen above this: lagging. */
export const LATE_MS = 1000;
/** The page showing fewer than this share of the frames the edge handles: lagging. */
export const SLOW_SHARE = 0.5;

/**
 * `edgeLink`: the station's link (`connecting` | `live` | `lost`);
 * `videoState`: VideoLink.state; `sinceFrameMs`: since the last frame shown
 * (or since connecting, when none was); `latencyMs`: capture -> screen, or
 * null; `hadVideo`: whether this edge's video played before; `pageFps`,
 * `edgeFps`: frames shown a second, frames the edge handles a second (the
 * station's measure).
 * Returns `{link, reconnect}`: the state to show (`connecting`, `live`,
 * `lagging`, `lost`, `reconnecting`) and whether to open the video again.
 */
export function linkState({ edgeLink, videoState, sinceFrameMs, latencyMs, hadVideo, pageFps, edgeFps }) {
  const starting = hadVideo ? 'reconnecting' : 'connecting';
  if (edgeLink === 'lost') return { link: 'lost', reconnect: false };
  if (edgeLink !== 'live') return { link: starting, reconnect: false };
  if (videoState === 'idle' || videoState === 'failed') return { link: starting, reconnect: true };
  if (videoState === 'connecting' && sinceFrameMs < LOST_MS) return { link: starting, reconnect: false };
  if (sinceFrameMs >= LOST_MS) return { link: 'lost', reconnect: true };
  const slow = edgeFps > 0 && pageFps < SLOW_SHARE * edgeFps;
  if (sinceFrameMs >= LAGGING_MS || (latencyMs ?? 0) >= LATE_MS || slow) return { link: 'lagging', reconnect: false };
  return { link: 'live', reconnect: false };
}
