//! Frame sources: where the edge's video comes from ([`rtsp`]: an RTSP/H.264 camera).

pub mod rtsp;
