#!/usr/bin/env python3
"""An RTSP/H.264 camera on this machine: GStreamer's RTSP server streaming a
sequence folder's frames (the tests' camera) or a V4L2 device (a drone's
camera for `clickbait-edge serve --source rtsp://...`).

    rtsp_server.py --seq DIR [--fps 30] [--loop] [--codec h264|jpeg] [--bitrate KBPS] [--auth USER:PASSWORD]
    rtsp_server.py --device /dev/video0 [--fps 30] [--size 1280x720] [--listen ADDR] [--port N]

Serves rtsp://ADDR:PORT/stream (127.0.0.1 and a free port unless told) and
prints that URL as its first line of stdout once it listens. Each client gets
its own pipeline: from the folder's first frame (img/000001.jpg on), or the
device opened anew. Without --loop a folder plays once, and a client is
disconnected once its last frame has been sent, so it sees the stream end.
Needs Debian's python3-gi, gir1.2-gst-rtsp-server-1.0 and
gstreamer1.0-plugins-{base,good,ugly} (scripts/test installs them).
"""

import argparse
import os
import sys

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstRtspServer", "1.0")
from gi.repository import GLib, Gst, GstRtspServer  # noqa: E402

# How long after the last frame a client is disconnected: time for the last
# packets to leave the server's send queue.
DISCONNECT_AFTER_EOS_MS = 500


def launch_line(args):
    if args.seq:
        frames = os.path.join(args.seq, "img", "%06d.jpg")
        source = (
            f'multifilesrc location="{frames}" start-index=1 loop={str(args.loop).lower()} '
            f'caps="image/jpeg,framerate={args.fps}/1" ! jpegdec ! videoconvert ! video/x-raw,format=RGB'
        )
        # Through RGB: jpegdec's YUV is full range but not converted as such
        # on its way to the encoder's limited range (pictures 7-11 levels too dark).
    else:
        width, _, height = args.size.partition("x")
        source = (
            f'v4l2src device="{args.device}" ! videoconvert ! videoscale ! videorate ! '
            f"video/x-raw,width={width},height={height},framerate={args.fps}/1"
        )
    if args.codec == "h264":
        # BT.601 limited range, the matrix the client converts with; no
        # B-frames (zerolatency), a key frame every second.
        encode = (
            "videoconvert ! video/x-raw,format=I420,colorimetry=bt601 ! "
            f"x264enc tune=zerolatency speed-preset=ultrafast bitrate={args.bitrate} "
            f"key-int-max={args.fps} ! rtph264pay name=pay0 pt=96 config-interval=-1"
        )
    else:
        encode = "videoconvert ! video/x-raw,format=I420 ! jpegenc ! rtpjpegpay name=pay0 pt=26"
    return f"( {source} ! {encode} )"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--seq", help="sequence folder (its img/ frames)")
    source.add_argument("--device", help="V4L2 device, e.g. /dev/video0")
    parser.add_argument("--fps", type=int, default=30)
    parser.add_argument("--size", default="1280x720", help="WxH a device's frames are scaled to")
    parser.add_argument("--loop", action="store_true", help="replay the folder forever")
    parser.add_argument("--codec", choices=["h264", "jpeg"], default="h264")
    parser.add_argument("--bitrate", type=int, default=4000, help="H.264 kbit/s")
    parser.add_argument("--auth", help="USER:PASSWORD that clients must send (basic auth)")
    parser.add_argument("--listen", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--port", type=int, default=0, help="port (0: a free one)")
    args = parser.parse_args()
    if args.seq and not os.path.isfile(os.path.join(args.seq, "img", "000001.jpg")):
        sys.exit(f"{args.seq}: no img/000001.jpg (not a sequence folder)")

    Gst.init(None)
    loop = GLib.MainLoop()
    server = GstRtspServer.RTSPServer()
    server.set_address(args.listen)
    server.set_service(str(args.port))

    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(launch_line(args))
    factory.set_shared(False)

    def disconnect_everyone():
        server.client_filter(lambda _server, _client: GstRtspServer.RTSPFilterResult.REMOVE)
        return GLib.SOURCE_REMOVE

    def on_event(_pad, info):
        if info.get_event().type == Gst.EventType.EOS:
            GLib.timeout_add(DISCONNECT_AFTER_EOS_MS, disconnect_everyone)
        return Gst.PadProbeReturn.OK

    def on_media(_factory, media):
        pay = media.get_element().get_by_name("pay0")
        pay.get_static_pad("src").add_probe(Gst.PadProbeType.EVENT_DOWNSTREAM, on_event)

    factory.connect("media-configure", on_media)

    if args.auth:
        user, _, password = args.auth.partition(":")
        auth = GstRtspServer.RTSPAuth()
        token = GstRtspServer.RTSPToken()
        token.set_string("media.factory.role", "user")
        auth.add_basic(GstRtspServer.RTSPAuth.make_basic(user, password), token)
        server.set_auth(auth)
        permissions = GstRtspServer.RTSPPermissions()
        permissions.add_permission_for_role("user", "media.factory.access", True)
        permissions.add_permission_for_role("user", "media.factory.construct", True)
        factory.set_permissions(permissions)

    server.get_mount_points().add_factory("/stream", factory)
    if server.attach(None) == 0:
        sys.exit(f"the RTSP server could not listen on {args.listen}:{args.port}")
    print(f"rtsp://{args.listen}:{server.get_bound_port()}/stream", flush=True)
    loop.run()


if __name__ == "__main__":
    main()
