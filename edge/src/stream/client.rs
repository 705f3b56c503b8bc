//! A viewer in Rust: what a browser does with the edge's stream, minus the
//! drawing. It offers, receives the VP8 track, reassembles and decodes each
//! frame with libvpx, and reads the overlays from its data channel. The
//! tests and `bench-stream` use it; a ground station can too.

use super::overlay::OverlayMessage;
use super::peer::{self, PeerEvents};
use super::vp8::{Decoder, Luma};
use super::StreamError;
use bytes::Bytes;
use rtc::rtp;
use rtc::rtp::codec::vp8::Vp8Packet;
use rtc::rtp::packetizer::Depacketizer;
use rtc::rtp_transceiver::rtp_sender::RtpCodecKind;
use std::net::SocketAddr;
use std::sync::mpsc as std_mpsc;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::mpsc;
use webrtc::data_channel::{DataChannel, DataChannelEvent};
use webrtc::media_stream::track_remote::{TrackRemote, TrackRemoteEvent};
use webrtc::peer_connection::{PeerConnection, RTCSessionDescription};
use webrtc::rtp_transceiver::{RTCRtpTransceiverDirection, RTCRtpTransceiverInit};

/// Decoded frames and overlays a viewer holds before new ones are dropped.
const BACKLOG: usize = 256;
/// Label of the data channel the viewer opens for the overlays.
pub const OVERLAY_CHANNEL: &str = "overlays";

/// One frame the viewer decoded.
#[derive(Clone, Debug)]
pub struct ViewerFrame {
    /// The RTP timestamp of its packets: match it to
    /// [`OverlayMessage::rtp_timestamp`].
    pub rtp_timestamp: u32,
    /// When its last packet arrived.
    pub received: Instant,
    /// When it was decoded.
    pub decoded: Instant,
    /// Its luma plane.
    pub luma: Luma,
}

/// What a viewer receives.
#[derive(Clone, Debug)]
pub enum ViewerEvent {
    /// A decoded video frame.
    Frame(ViewerFrame),
    /// An overlay from the data channel.
    Overlay(OverlayMessage),
}

/// A Rust peer watching an edge's stream.
pub struct Viewer {
    pc: Arc<dyn PeerConnection>,
    frames: mpsc::Receiver<ViewerFrame>,
    overlays: mpsc::Receiver<OverlayMessage>,
}

impl Viewer {
    /// Creates the peer (UDP bound to `udp_addr`) and its offer: a
    /// receive-only VP8 transceiver and the overlay data channel, with its
    /// candidates gathered. Hand the SDP to the edge, its answer to
    /// [`Viewer::accept`].
    pub async fn offer(udp_addr: SocketAddr) -> Result<(Viewer, String), StreamError> {
        let (pc, events) = peer::build(udp_addr, usize::MAX).await?;
        match Self::start(&pc, events).await {
            Ok((frames, overlays, sdp)) => Ok((Viewer { pc, frames, overlays }, sdp)),
            Err(error) => {
                let _ = pc.close().await;
                Err(error)
            }
        }
    }

    async fn start(
        pc: &Arc<dyn PeerConnection>,
        mut events: PeerEvents,
    ) -> Result<
        (
            mpsc::Receiver<ViewerFrame>,
            mpsc::Receiver<OverlayMessage>,
            String,
        ),
        StreamError,
    > {
        pc.add_transceiver_from_kind(
            RtpCodecKind::Video,
            Some(RTCRtpTransceiverInit {
                direction: RTCRtpTransceiverDirection::Recvonly,
                ..Default::default()
            }),
        )
        .await?;
        let channel = pc.create_data_channel(OVERLAY_CHANNEL, None).await?;
        let offer = pc.create_offer(None).await?;
        pc.set_local_description(offer).await?;
        let sdp = peer::gathered_sdp(pc, &mut events.gathered).await?;

        let (overlays_tx, overlays) = mpsc::channel(BACKLOG);
        tokio::spawn(read_overlays(channel, overlays_tx));
        let (frames_tx, frames) = mpsc::channel(BACKLOG);
        let mut tracks = events.tracks;
        tokio::spawn(async move {
            // One video track; the decoder thread ends with the track.
            if let Some(track) = tracks.recv().await {
                let decoder = Decoder::new();
                let (packets_tx, packets_rx) = std_mpsc::sync_channel(BACKLOG);
                if let Ok(decoder) = decoder {
                    std::thread::spawn(move || decode_frames(decoder, packets_rx, frames_tx));
                    read_track(track, packets_tx).await;
                }
            }
        });
        Ok((frames, overlays, sdp))
    }

    /// Applies the edge's answer; the media starts once connected.
    pub async fn accept(&self, answer_sdp: String) -> Result<(), StreamError> {
        let answer = RTCSessionDescription::answer(answer_sdp).map_err(StreamError::Sdp)?;
        self.pc
            .set_remote_description(answer)
            .await
            .map_err(StreamError::Sdp)
    }

    /// The next decoded frame or overlay message, whichever comes first;
    /// `None` once both the track and the channel ended.
    pub async fn next(&mut self) -> Option<ViewerEvent> {
        tokio::select! {
            Some(frame) = self.frames.recv() => Some(ViewerEvent::Frame(frame)),
            Some(overlay) = self.overlays.recv() => Some(ViewerEvent::Overlay(overlay)),
            else => None,
        }
    }

    /// Leaves: closes the connection (the edge sees it close).
    pub async fn close(&self) -> Result<(), StreamError> {
        Ok(self.pc.close().await?)
    }
}

/// Parses each text message of the overlay channel; one that is not an
/// overlay is skipped, and one that finds the backlog full is dropped.
async fn read_overlays(channel: Arc<dyn DataChannel>, overlays: mpsc::Sender<OverlayMessage>) {
    while let Some(event) = channel.poll().await {
        if let DataChannelEvent::OnMessage(message) = event {
            if let Ok(overlay) = serde_json::from_slice::<OverlayMessage>(&message.data) {
                let _ = overlays.try_send(overlay);
            }
        }
    }
}

/// Reassembles the track's RTP packets into whole VP8 frames (one RTP
/// timestamp, from the packet with the start bit to the one with the marker
/// bit, no sequence number missing) and hands them to the decoder thread.
async fn read_track(track: Arc<dyn TrackRemote>, frames: std_mpsc::SyncSender<(u32, Instant, Bytes)>) {
    let mut assembler = Assembler::default();
    while let Some(event) = track.poll().await {
        if let TrackRemoteEvent::OnRtpPacket(packet) = event {
            if let Some(frame) = assembler.push(&packet) {
                if let Err(std_mpsc::TrySendError::Disconnected(_)) =
                    frames.try_send((packet.header.timestamp, Instant::now(), frame))
                {
                    return;
                }
            }
        }
    }
}

/// Decodes frames until the track or the viewer is gone. A frame that does
/// not decode (its references were lost) is skipped; the edge's next key
/// frame repairs the picture.
fn decode_frames(
    mut decoder: Decoder,
    packets: std_mpsc::Receiver<(u32, Instant, Bytes)>,
    frames: mpsc::Sender<ViewerFrame>,
) {
    while let Ok((rtp_timestamp, received, data)) = packets.recv() {
        if let Ok(Some(luma)) = decoder.decode(&data) {
            let frame = ViewerFrame {
                rtp_timestamp,
                received,
                decoded: Instant::now(),
                luma,
            };
            if let Err(mpsc::error::TrySendError::Closed(_)) = frames.try_send(frame) {
                return;
            }
        }
    }
}

/// One frame being put together from its packets.
#[derive(Default)]
struct Assembler {
    timestamp: Option<u32>,
    next_sequence: u16,
    data: Vec<u8>,
    broken: bool,
}

impl Assembler {
    /// Adds a packet; returns the frame it completes.
    fn push(&mut self, packet: &rtp::Packet) -> Option<Bytes> {
        let mut descriptor = Vp8Packet::default();
        let payload = descriptor.depacketize(&packet.payload);
        let header = &packet.header;
        if self.timestamp != Some(header.timestamp) {
            self.timestamp = Some(header.timestamp);
            self.data.clear();
            self.broken = !(descriptor.s == 1 && descriptor.pid == 0);
        } else if header.sequence_number != self.next_sequence {
            self.broken = true;
        }
        self.next_sequence = header.sequence_number.wrapping_add(1);
        match payload {
            Ok(payload) => self.data.extend_from_slice(&payload),
            Err(_) => self.broken = true,
        }
        if !header.marker {
            return None;
        }
        let complete = !self.broken;
        self.timestamp = None;
        complete.then(|| Bytes::from(std::mem::take(&mut self.data)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtc::rtp::packetizer::Payloader;

    fn packets(timestamp: u32, first_sequence: u16, frame: &[u8]) -> Vec<rtp::Packet> {
        let mut payloader = rtc::rtp::codec::vp8::Vp8Payloader::default();
        payloader.enable_picture_id = true;
        let payloads = payloader.payload(100, &Bytes::copy_from_slice(frame)).unwrap();
        let last = payloads.len() - 1;
        payloads
            .into_iter()
            .enumerate()
            .map(|(i, payload)| rtp::Packet {
                header: rtp::Header {
                    marker: i == last,
                    sequence_number: first_sequence.wrapping_add(i as u16),
                    timestamp,
                    ..Default::default()
                },
                payload,
            })
            .collect()
    }

    #[test]
    fn frames_come_back_whole_and_broken_ones_are_dropped() {
        let frame: Vec<u8> = (0..350u32).map(|i| (i % 251) as u8).collect();
        let mut assembler = Assembler::default();
        let first = packets(3000, 65_534, &frame);
        assert!(first.len() > 3);
        let out: Vec<Bytes> = first.iter().filter_map(|p| assembler.push(p)).collect();
        assert_eq!(
            out,
            vec![Bytes::from(frame.clone())],
            "across the sequence number wrap"
        );

        let mut second = packets(6000, 2, &frame);
        second.remove(1);
        assert!(
            second.iter().all(|p| assembler.push(p).is_none()),
            "a lost packet"
        );

        let third = packets(9000, 20, &frame);
        assert!(
            third[1..].iter().all(|p| assembler.push(p).is_none()),
            "no start packet"
        );

        let fourth = packets(12_000, 40, &frame);
        let out: Vec<Bytes> = fourth.iter().filter_map(|p| assembler.push(p)).collect();
        assert_eq!(out.len(), 1, "recovers on the next frame");
    }
}
