//! One viewer on the edge: its peer connection, its VP8 track and the task
//! that sends it every encoded frame and its overlay.

use super::hub::{EncodedFrame, Shared};
use super::peer::{self, PeerEvents};
use super::StreamError;
use rtc::media_stream::MediaStreamTrack;
use rtc::rtp;
use rtc::rtp::codec::vp8::Vp8Payloader;
use rtc::rtp::packetizer::Payloader;
use rtc::rtp_transceiver::rtp_sender::{RTCRtpCodingParameters, RTCRtpEncodingParameters, RtpCodecKind};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::OwnedSemaphorePermit;
use webrtc::data_channel::DataChannel;
use webrtc::media_stream::track_local::static_rtp::TrackLocalStaticRTP;
use webrtc::media_stream::track_local::TrackLocal;
use webrtc::peer_connection::{PeerConnection, RTCPeerConnectionState, RTCSessionDescription};
use webrtc::rtp_transceiver::RtpSender;

/// How long a viewer that got its answer may take to connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// RTP payload size: below the common 1280-1500 byte path MTUs after the
/// SRTP, UDP and IP headers.
const RTP_MTU: usize = 1200;
/// Bytes of overlays a viewer's data channel may hold unsent before new
/// ones are dropped: about a second of them.
const OVERLAY_BUFFER: usize = 64 * 1024;

/// Answers `offer_sdp` and spawns the viewer's task on the current tokio
/// runtime.
pub(crate) async fn connect(shared: Arc<Shared>, offer_sdp: String) -> Result<String, StreamError> {
    let permit = Arc::clone(&shared.viewer_slots)
        .try_acquire_owned()
        .map_err(|_| StreamError::TooManyViewers(shared.config.max_viewers))?;
    let offer = RTCSessionDescription::offer(offer_sdp).map_err(StreamError::Sdp)?;
    let (pc, mut events) = peer::build(shared.config.udp_addr, OVERLAY_BUFFER).await?;
    let ssrc = rand::random::<u32>();
    let answer = match answer(&pc, &mut events, offer, ssrc).await {
        Ok(answer) => answer,
        Err(error) => {
            let _ = pc.close().await;
            return Err(error);
        }
    };
    let (track, sender, answer_sdp) = answer;
    tokio::spawn(
        Session {
            shared,
            pc,
            events,
            track,
            sender,
            ssrc,
            _permit: permit,
        }
        .run(),
    );
    Ok(answer_sdp)
}

type Answer = (Arc<TrackLocalStaticRTP>, Arc<dyn RtpSender>, String);

/// Adds the viewer's track and answers the offer, candidates gathered.
async fn answer(
    pc: &Arc<dyn PeerConnection>,
    events: &mut PeerEvents,
    offer: RTCSessionDescription,
    ssrc: u32,
) -> Result<Answer, StreamError> {
    let track = Arc::new(TrackLocalStaticRTP::new(MediaStreamTrack::new(
        "clickbait-edge".to_owned(),
        "video".to_owned(),
        "edge camera".to_owned(),
        RtpCodecKind::Video,
        vec![RTCRtpEncodingParameters {
            rtp_coding_parameters: RTCRtpCodingParameters {
                ssrc: Some(ssrc),
                ..Default::default()
            },
            codec: peer::vp8_codec(),
            ..Default::default()
        }],
    )));
    let sender = pc.add_track(Arc::clone(&track) as Arc<dyn TrackLocal>).await?;
    pc.set_remote_description(offer).await.map_err(StreamError::Sdp)?;
    let answer = pc.create_answer(None).await?;
    pc.set_local_description(answer).await?;
    let sdp = peer::gathered_sdp(pc, &mut events.gathered).await?;
    Ok((track, sender, sdp))
}

struct Session {
    shared: Arc<Shared>,
    pc: Arc<dyn PeerConnection>,
    events: PeerEvents,
    track: Arc<TrackLocalStaticRTP>,
    sender: Arc<dyn RtpSender>,
    ssrc: u32,
    /// The viewer's slot among `max_viewers`, given back when the task ends.
    _permit: OwnedSemaphorePermit,
}

impl Session {
    /// Streams until the viewer leaves (its connection disconnects, fails or
    /// closes) or the hub stops.
    async fn run(mut self) {
        let connected = tokio::time::timeout(CONNECT_TIMEOUT, peer::connected(&mut self.events.state)).await;
        if matches!(connected, Ok(Ok(()))) {
            let shared = Arc::clone(&self.shared);
            shared.counters.viewers.fetch_add(1, Ordering::Relaxed);
            self.stream().await;
            shared.counters.viewers.fetch_sub(1, Ordering::Relaxed);
        }
        let _ = self.pc.close().await;
    }

    async fn stream(&mut self) {
        let Some(payload_type) = self.payload_type().await else {
            return;
        };
        let shared = Arc::clone(&self.shared);
        let mut frames = shared.subscribe();
        shared.keyframe_wanted.store(true, Ordering::Relaxed);
        let mut payloader = Vp8Payloader::default();
        payloader.enable_picture_id = true;
        let mut sequence_number = rand::random::<u16>();
        let mut overlays: Option<Arc<dyn DataChannel>> = None;
        let mut waiting_for_keyframe = true;
        loop {
            tokio::select! {
                frame = frames.recv() => match frame {
                    Ok(frame) => {
                        if waiting_for_keyframe && !frame.keyframe {
                            continue;
                        }
                        waiting_for_keyframe = false;
                        if let Some(channel) = &overlays {
                            if channel.try_send_text(&frame.overlay_json).await.is_err() {
                                shared.counters.overlays_dropped.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        let sent = self
                            .send_frame(&frame, &mut payloader, payload_type, &mut sequence_number)
                            .await;
                        if sent.is_err() {
                            return;
                        }
                    }
                    Err(RecvError::Lagged(skipped)) => {
                        shared.counters.viewer_frames_skipped.fetch_add(skipped, Ordering::Relaxed);
                        shared.keyframe_wanted.store(true, Ordering::Relaxed);
                        waiting_for_keyframe = true;
                    }
                    Err(RecvError::Closed) => return,
                },
                Some(channel) = self.events.data_channels.recv() => {
                    overlays.get_or_insert(channel);
                }
                changed = self.events.state.changed() => {
                    let state = *self.events.state.borrow();
                    // Disconnected: the viewer stopped answering ICE consent
                    // checks (it closed, or vanished) for 5 s; its slot is
                    // given back, and a viewer that comes back offers again.
                    let gone = matches!(
                        state,
                        RTCPeerConnectionState::Disconnected
                            | RTCPeerConnectionState::Failed
                            | RTCPeerConnectionState::Closed
                    );
                    if changed.is_err() || gone {
                        return;
                    }
                }
            }
        }
    }

    /// The payload type the answer gave VP8 (the offer's number for it).
    async fn payload_type(&self) -> Option<u8> {
        let parameters = self.sender.get_parameters().await.ok()?;
        parameters
            .rtp_parameters
            .codecs
            .first()
            .map(|codec| codec.payload_type)
    }

    /// Packetizes one frame (RFC 7741) with its frame id's RTP timestamp.
    async fn send_frame(
        &self,
        frame: &EncodedFrame,
        payloader: &mut Vp8Payloader,
        payload_type: u8,
        sequence_number: &mut u16,
    ) -> Result<(), StreamError> {
        let payloads = payloader.payload(RTP_MTU, &frame.data)?;
        let last = payloads.len().saturating_sub(1);
        for (index, payload) in payloads.into_iter().enumerate() {
            let packet = rtp::Packet {
                header: rtp::Header {
                    version: 2,
                    marker: index == last,
                    payload_type,
                    sequence_number: *sequence_number,
                    timestamp: frame.rtp_timestamp,
                    ssrc: self.ssrc,
                    ..Default::default()
                },
                payload,
            };
            *sequence_number = sequence_number.wrapping_add(1);
            self.track.write_rtp(packet).await?;
        }
        Ok(())
    }
}
