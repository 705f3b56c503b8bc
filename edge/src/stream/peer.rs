//! A `webrtc` peer connection set up the same way on both ends: VP8 only,
//! no ICE servers (host candidates on the given address), and its events
//! forwarded to channels. The crate's callbacks only `try_send`, so they
//! never stall its driver.

use super::StreamError;
use rtc::peer_connection::configuration::media_engine::MIME_TYPE_VP8;
use rtc::rtp_transceiver::rtp_sender::{RTCPFeedback, RTCRtpCodec, RTCRtpCodecParameters, RtpCodecKind};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use webrtc::data_channel::DataChannel;
use webrtc::media_stream::track_remote::TrackRemote;
use webrtc::peer_connection::{
    register_default_interceptors, MediaEngine, PeerConnection, PeerConnectionBuilder,
    PeerConnectionEventHandler, RTCIceGatheringState, RTCPeerConnectionState, Registry,
};

/// Payload type the edge offers VP8 under (a browser's offer may pick another;
/// the answer follows the offer).
const VP8_PAYLOAD_TYPE: u8 = 96;

/// How long ICE gathering of host candidates may take.
pub(crate) const GATHER_TIMEOUT: Duration = Duration::from_secs(5);

/// The VP8 codec both ends register, with the feedback a browser expects.
pub(crate) fn vp8_codec() -> RTCRtpCodec {
    let feedback = |typ: &str, parameter: &str| RTCPFeedback {
        typ: typ.to_owned(),
        parameter: parameter.to_owned(),
    };
    RTCRtpCodec {
        mime_type: MIME_TYPE_VP8.to_owned(),
        clock_rate: super::overlay::VIDEO_CLOCK_RATE as u32,
        channels: 0,
        sdp_fmtp_line: String::new(),
        rtcp_feedback: vec![
            feedback("nack", ""),
            feedback("nack", "pli"),
            feedback("ccm", "fir"),
        ],
    }
}

/// The receiving ends of a peer connection's events.
pub(crate) struct PeerEvents {
    /// One message when ICE gathering completes.
    pub gathered: mpsc::Receiver<()>,
    /// The connection state, latest value.
    pub state: watch::Receiver<RTCPeerConnectionState>,
    /// Data channels the remote peer opened.
    pub data_channels: mpsc::Receiver<Arc<dyn DataChannel>>,
    /// Tracks the remote peer sends.
    pub tracks: mpsc::Receiver<Arc<dyn TrackRemote>>,
}

struct Forwarder {
    gathered: mpsc::Sender<()>,
    state: watch::Sender<RTCPeerConnectionState>,
    data_channels: mpsc::Sender<Arc<dyn DataChannel>>,
    tracks: mpsc::Sender<Arc<dyn TrackRemote>>,
}

#[async_trait::async_trait]
impl PeerConnectionEventHandler for Forwarder {
    async fn on_ice_gathering_state_change(&self, state: RTCIceGatheringState) {
        if state == RTCIceGatheringState::Complete {
            let _ = self.gathered.try_send(());
        }
    }

    async fn on_connection_state_change(&self, state: RTCPeerConnectionState) {
        self.state.send_replace(state);
    }

    async fn on_data_channel(&self, data_channel: Arc<dyn DataChannel>) {
        let _ = self.data_channels.try_send(data_channel);
    }

    async fn on_track(&self, track: Arc<dyn TrackRemote>) {
        let _ = self.tracks.try_send(track);
    }
}

/// Builds a peer connection whose UDP socket is bound to `udp_addr`
/// (port 0: any free port), with a bounded data-channel send buffer so that
/// `try_send` fails fast on a slow viewer instead of queueing without end.
pub(crate) async fn build(
    udp_addr: SocketAddr,
    data_channel_buffer: usize,
) -> Result<(Arc<dyn PeerConnection>, PeerEvents), StreamError> {
    let mut media_engine = MediaEngine::default();
    media_engine.register_codec(
        RTCRtpCodecParameters {
            rtp_codec: vp8_codec(),
            payload_type: VP8_PAYLOAD_TYPE,
        },
        RtpCodecKind::Video,
    )?;
    let registry = register_default_interceptors(Registry::new(), &mut media_engine)?;
    let (gathered_tx, gathered) = mpsc::channel(1);
    let (state_tx, state) = watch::channel(RTCPeerConnectionState::New);
    let (data_channels_tx, data_channels) = mpsc::channel(4);
    let (tracks_tx, tracks) = mpsc::channel(4);
    let handler = Arc::new(Forwarder {
        gathered: gathered_tx,
        state: state_tx,
        data_channels: data_channels_tx,
        tracks: tracks_tx,
    });
    let pc = PeerConnectionBuilder::new()
        .with_media_engine(media_engine)
        .with_interceptor_registry(registry)
        .with_handler(handler)
        .with_udp_addrs(vec![udp_addr])
        .with_data_channel_send_buffer_limit(data_channel_buffer)
        .build()
        .await?;
    let events = PeerEvents {
        gathered,
        state,
        data_channels,
        tracks,
    };
    Ok((Arc::new(pc), events))
}

/// Waits (at most [`GATHER_TIMEOUT`]) until ICE gathering completes, then
/// returns the local description's SDP with its candidates (non-trickle).
pub(crate) async fn gathered_sdp(
    pc: &Arc<dyn PeerConnection>,
    gathered: &mut mpsc::Receiver<()>,
) -> Result<String, StreamError> {
    tokio::time::timeout(GATHER_TIMEOUT, gathered.recv())
        .await
        .map_err(|_| StreamError::Timeout("ICE gathering"))?;
    let local = pc
        .local_description()
        .await
        .ok_or(StreamError::Timeout("a local description"))?;
    Ok(local.sdp)
}

/// Waits until the connection is connected (`Ok`) or has failed or closed.
pub(crate) async fn connected(
    state: &mut watch::Receiver<RTCPeerConnectionState>,
) -> Result<(), StreamError> {
    loop {
        match *state.borrow_and_update() {
            RTCPeerConnectionState::Connected => return Ok(()),
            RTCPeerConnectionState::Failed | RTCPeerConnectionState::Closed => {
                return Err(StreamError::Closed)
            }
            _ => {}
        }
        state.changed().await.map_err(|_| StreamError::Closed)?;
    }
}
