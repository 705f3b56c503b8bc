//! VP8 with libvpx (Debian's `libvpx-dev`, through `env-libvpx-sys`'s
//! pre-generated bindings): the edge's real-time encoder and the decoder a
//! Rust viewer checks the track with.
//!
//! The encoder is set up for live video, not for files: one pass, constant
//! bit rate, no look-ahead (`g_lag_in_frames = 0`, so every frame leaves the
//! encoder as soon as it went in), the real-time deadline with the fastest
//! speed step, and a key frame at least every `keyframe_interval` frames and
//! whenever a new viewer asks for one.

use image::RgbImage;
use std::ffi::CStr;
use std::mem::MaybeUninit;
use std::os::raw::c_int;
use vpx_sys::*;

/// A libvpx call that failed.
#[derive(Debug, thiserror::Error)]
#[error("libvpx {call}: {message}")]
pub struct CodecError {
    /// The libvpx function that failed.
    pub call: &'static str,
    /// libvpx's description of the error, with its detail when it gave one.
    pub message: String,
}

/// How to encode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncoderConfig {
    /// Frame width in pixels (even).
    pub width: u32,
    /// Frame height in pixels (even).
    pub height: u32,
    /// Frames per second the rate control plans for.
    pub fps: u32,
    /// Target bit rate in kbit/s.
    pub bitrate_kbps: u32,
    /// Encoder threads (libvpx splits a frame into token partitions).
    pub threads: u32,
    /// At most this many frames between two key frames.
    pub keyframe_interval: u32,
}

/// One encoded frame.
#[derive(Clone, Debug)]
pub struct Encoded {
    /// The VP8 bitstream of the frame.
    pub data: Vec<u8>,
    /// Whether it is a key frame (decodable on its own).
    pub keyframe: bool,
}

/// libvpx's VP8 encoder with its input buffer, reused for every frame.
pub struct Encoder {
    // Boxed: libvpx is handed the context's address once and keeps using it.
    ctx: Box<vpx_codec_ctx_t>,
    image: Box<vpx_image_t>,
    i420: Vec<u8>,
    width: u32,
    height: u32,
}

// SAFETY: a libvpx context has no thread affinity; `Encoder` owns its
// context and buffers and is used through `&mut self` only.
unsafe impl Send for Encoder {}

impl Encoder {
    /// Opens an encoder for frames of `config`'s size.
    pub fn new(config: &EncoderConfig) -> Result<Self, CodecError> {
        let EncoderConfig {
            width,
            height,
            fps,
            bitrate_kbps,
            threads,
            keyframe_interval,
        } = *config;
        if width == 0 || height == 0 || width % 2 != 0 || height % 2 != 0 || fps == 0 {
            return Err(CodecError {
                call: "vpx_codec_enc_init",
                message: format!("frame size {width}x{height} at {fps} fps (even sizes and fps > 0 needed)"),
            });
        }
        // SAFETY: the interface is static; the config is plain data that
        // libvpx fills in.
        let iface = unsafe { vpx_codec_vp8_cx() };
        let mut cfg = unsafe { MaybeUninit::<vpx_codec_enc_cfg_t>::zeroed().assume_init() };
        check("vpx_codec_enc_config_default", None, unsafe {
            vpx_codec_enc_config_default(iface, &mut cfg, 0)
        })?;
        cfg.g_w = width;
        cfg.g_h = height;
        cfg.g_timebase = vpx_rational {
            num: 1,
            den: fps as c_int,
        };
        cfg.g_threads = threads.max(1);
        cfg.g_pass = vpx_enc_pass::VPX_RC_ONE_PASS;
        cfg.g_lag_in_frames = 0;
        cfg.g_error_resilient = VPX_ERROR_RESILIENT_DEFAULT;
        cfg.rc_end_usage = vpx_rc_mode::VPX_CBR;
        cfg.rc_target_bitrate = bitrate_kbps.max(1);
        // Never skip a frame: every frame id the hub hands over reaches the
        // viewers, so overlays always have their frame.
        cfg.rc_dropframe_thresh = 0;
        cfg.rc_resize_allowed = 0;
        cfg.rc_min_quantizer = 4;
        cfg.rc_max_quantizer = 56;
        cfg.rc_undershoot_pct = 95;
        cfg.rc_buf_sz = 1000;
        cfg.rc_buf_initial_sz = 500;
        cfg.rc_buf_optimal_sz = 600;
        cfg.kf_mode = vpx_kf_mode::VPX_KF_AUTO;
        cfg.kf_min_dist = 0;
        cfg.kf_max_dist = keyframe_interval.max(1);

        let (w, h) = (width as usize, height as usize);
        let mut i420 = vec![0u8; w * h + 2 * (w / 2) * (h / 2)];
        let mut image = Box::new(unsafe { MaybeUninit::<vpx_image_t>::zeroed().assume_init() });
        // SAFETY: `i420` holds a whole I420 frame of this size and is never
        // reallocated, so the plane pointers libvpx stores stay valid.
        let wrapped = unsafe {
            vpx_img_wrap(
                &mut *image,
                vpx_img_fmt::VPX_IMG_FMT_I420,
                width,
                height,
                1,
                i420.as_mut_ptr(),
            )
        };
        if wrapped.is_null() {
            return Err(CodecError {
                call: "vpx_img_wrap",
                message: "could not wrap the frame buffer".into(),
            });
        }
        let mut ctx = Box::new(unsafe { MaybeUninit::<vpx_codec_ctx_t>::zeroed().assume_init() });
        // SAFETY: ctx and cfg are valid for the call; ctx is boxed, so its
        // address stays what libvpx saw.
        check("vpx_codec_enc_init", None, unsafe {
            vpx_codec_enc_init_ver(&mut *ctx, iface, &cfg, 0, VPX_ENCODER_ABI_VERSION as c_int)
        })?;
        // From here on `Drop` destroys the context, whatever fails next.
        let mut encoder = Self {
            ctx,
            image,
            i420,
            width,
            height,
        };
        let ctx = &mut *encoder.ctx as *mut vpx_codec_ctx_t;
        // Speed step 10..16 trades quality for time in real-time mode; -12
        // (negative: a fixed step, not adapted to the deadline) keeps a
        // 720x720 frame at a few milliseconds on two cores.
        control(ctx, vp8e_enc_control_id::VP8E_SET_CPUUSED, -12)?;
        control(ctx, vp8e_enc_control_id::VP8E_SET_NOISE_SENSITIVITY, 0)?;
        control(ctx, vp8e_enc_control_id::VP8E_SET_STATIC_THRESHOLD, 1)?;
        control(
            ctx,
            vp8e_enc_control_id::VP8E_SET_TOKEN_PARTITIONS,
            vp8e_token_partitions::VP8_FOUR_TOKENPARTITION as c_int,
        )?;
        Ok(encoder)
    }

    /// Frame width and height the encoder was opened for.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Encodes one frame (`pts` in frames); `keyframe` forces a key frame.
    /// `image` must be of the encoder's size.
    pub fn encode(&mut self, image: &RgbImage, pts: i64, keyframe: bool) -> Result<Encoded, CodecError> {
        if image.dimensions() != (self.width, self.height) {
            return Err(CodecError {
                call: "vpx_codec_encode",
                message: format!(
                    "frame of {}x{} given to an encoder of {}x{}",
                    image.width(),
                    image.height(),
                    self.width,
                    self.height
                ),
            });
        }
        rgb_to_i420(image, &mut self.i420);
        let flags = if keyframe {
            VPX_EFLAG_FORCE_KF as vpx_enc_frame_flags_t
        } else {
            0
        };
        let ctx = &mut *self.ctx as *mut vpx_codec_ctx_t;
        // SAFETY: the image wraps `self.i420`, alive and of the right size.
        check("vpx_codec_encode", Some(ctx), unsafe {
            vpx_codec_encode(ctx, &*self.image, pts, 1, flags, VPX_DL_REALTIME as _)
        })?;
        let mut out = Encoded {
            data: Vec::new(),
            keyframe: false,
        };
        let mut iter: vpx_codec_iter_t = std::ptr::null();
        loop {
            // SAFETY: packets are valid until the next call on the context.
            let packet = unsafe { vpx_codec_get_cx_data(ctx, &mut iter) };
            let Some(packet) = (unsafe { packet.as_ref() }) else {
                break;
            };
            if packet.kind != vpx_codec_cx_pkt_kind::VPX_CODEC_CX_FRAME_PKT {
                continue;
            }
            // SAFETY: a frame packet's union member is `frame`.
            let frame = unsafe { packet.data.frame };
            let bytes = unsafe { std::slice::from_raw_parts(frame.buf as *const u8, frame.sz as usize) };
            out.data.extend_from_slice(bytes);
            out.keyframe |= frame.flags & VPX_FRAME_IS_KEY != 0;
        }
        Ok(out)
    }
}

impl Drop for Encoder {
    fn drop(&mut self) {
        // SAFETY: the context was initialised in `new` and is destroyed once.
        unsafe {
            vpx_codec_destroy(&mut *self.ctx);
        }
    }
}

/// A decoded frame's luma (Y) plane, packed row after row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Luma {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` samples.
    pub samples: Vec<u8>,
}

impl Luma {
    /// Mean sample value.
    pub fn mean(&self) -> f64 {
        let sum: u64 = self.samples.iter().map(|&v| v as u64).sum();
        sum as f64 / self.samples.len().max(1) as f64
    }
}

/// libvpx's VP8 decoder.
pub struct Decoder {
    ctx: Box<vpx_codec_ctx_t>,
}

// SAFETY: as for `Encoder`.
unsafe impl Send for Decoder {}

impl Decoder {
    /// Opens a decoder.
    pub fn new() -> Result<Self, CodecError> {
        let mut ctx = Box::new(unsafe { MaybeUninit::<vpx_codec_ctx_t>::zeroed().assume_init() });
        let cfg = vpx_codec_dec_cfg_t {
            threads: 1,
            w: 0,
            h: 0,
        };
        // SAFETY: valid pointers for the call; ctx is boxed.
        check("vpx_codec_dec_init", None, unsafe {
            vpx_codec_dec_init_ver(
                &mut *ctx,
                vpx_codec_vp8_dx(),
                &cfg,
                0,
                VPX_DECODER_ABI_VERSION as c_int,
            )
        })?;
        Ok(Self { ctx })
    }

    /// Decodes one frame's bitstream into its luma plane (`None` when the
    /// decoder shows no frame for it).
    pub fn decode(&mut self, data: &[u8]) -> Result<Option<Luma>, CodecError> {
        let ctx = &mut *self.ctx as *mut vpx_codec_ctx_t;
        let len = u32::try_from(data.len()).map_err(|_| CodecError {
            call: "vpx_codec_decode",
            message: format!("frame of {} bytes", data.len()),
        })?;
        // SAFETY: `data` is valid for `len` bytes during the call.
        check("vpx_codec_decode", Some(ctx), unsafe {
            vpx_codec_decode(ctx, data.as_ptr(), len, std::ptr::null_mut(), 0)
        })?;
        let mut iter: vpx_codec_iter_t = std::ptr::null();
        let mut luma = None;
        // SAFETY: the image is valid until the next call on the context; its
        // Y plane has `d_h` rows of `stride[0]` bytes.
        while let Some(image) = unsafe { vpx_codec_get_frame(ctx, &mut iter).as_ref() } {
            let (w, h, stride) = (image.d_w as usize, image.d_h as usize, image.stride[0] as usize);
            let mut samples = Vec::with_capacity(w * h);
            for row in 0..h {
                let line = unsafe { std::slice::from_raw_parts(image.planes[0].add(row * stride), w) };
                samples.extend_from_slice(line);
            }
            luma = Some(Luma {
                width: image.d_w,
                height: image.d_h,
                samples,
            });
        }
        Ok(luma)
    }
}

impl Drop for Decoder {
    fn drop(&mut self) {
        // SAFETY: initialised in `new`, destroyed once.
        unsafe {
            vpx_codec_destroy(&mut *self.ctx);
        }
    }
}

/// Turns a libvpx status into a `Result`, with the context's detail.
fn check(
    call: &'static str,
    ctx: Option<*mut vpx_codec_ctx_t>,
    status: vpx_codec_err_t,
) -> Result<(), CodecError> {
    if status == vpx_codec_err_t::VPX_CODEC_OK {
        return Ok(());
    }
    // SAFETY: libvpx returns static or context-owned C strings (or null).
    let text = |p: *const std::os::raw::c_char| {
        (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    };
    let mut message =
        text(unsafe { vpx_codec_err_to_string(status) }).unwrap_or_else(|| format!("{status:?}"));
    if let Some(detail) = ctx.and_then(|ctx| text(unsafe { vpx_codec_error_detail(ctx) })) {
        message = format!("{message} ({detail})");
    }
    Err(CodecError { call, message })
}

/// Sets an integer encoder control.
fn control(ctx: *mut vpx_codec_ctx_t, id: vp8e_enc_control_id, value: c_int) -> Result<(), CodecError> {
    // SAFETY: every control used here takes one int.
    check("vpx_codec_control", Some(ctx), unsafe {
        vpx_codec_control_(ctx, id as c_int, value)
    })
}

/// RGB to I420 (BT.601, limited range: what a browser assumes of a VP8
/// stream without colour metadata), chroma averaged over each 2x2 block.
/// `out` holds the Y plane, then U, then V, of even-sized `image`.
fn rgb_to_i420(image: &RgbImage, out: &mut [u8]) {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let (cw, ch) = (w / 2, h / 2);
    let (y_plane, chroma) = out.split_at_mut(w * h);
    let (u_plane, v_plane) = chroma.split_at_mut(cw * ch);
    let rgb = image.as_raw();
    for (row, y_row) in y_plane.chunks_exact_mut(w).enumerate() {
        let src = &rgb[row * w * 3..(row + 1) * w * 3];
        for (y, px) in y_row.iter_mut().zip(src.chunks_exact(3)) {
            let (r, g, b) = (px[0] as i32, px[1] as i32, px[2] as i32);
            *y = (((66 * r + 129 * g + 25 * b + 128) >> 8) + 16) as u8;
        }
    }
    for cy in 0..ch {
        let top = &rgb[2 * cy * w * 3..(2 * cy + 1) * w * 3];
        let bottom = &rgb[(2 * cy + 1) * w * 3..(2 * cy + 2) * w * 3];
        let u_row = &mut u_plane[cy * cw..(cy + 1) * cw];
        let v_row = &mut v_plane[cy * cw..(cy + 1) * cw];
        for cx in 0..cw {
            let (mut r, mut g, mut b) = (0i32, 0i32, 0i32);
            for line in [top, bottom] {
                for px in line[cx * 6..cx * 6 + 6].chunks_exact(3) {
                    r += px[0] as i32;
                    g += px[1] as i32;
                    b += px[2] as i32;
                }
            }
            let (r, g, b) = ((r + 2) >> 2, (g + 2) >> 2, (b + 2) >> 2);
            u_row[cx] = (((-38 * r - 74 * g + 112 * b + 128) >> 8) + 128) as u8;
            v_row[cx] = (((112 * r - 94 * g - 18 * b + 128) >> 8) + 128) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(width: u32, height: u32) -> EncoderConfig {
        EncoderConfig {
            width,
            height,
            fps: 30,
            bitrate_kbps: 500,
            threads: 1,
            keyframe_interval: 30,
        }
    }

    fn grey(width: u32, height: u32, level: u8) -> RgbImage {
        RgbImage::from_pixel(width, height, image::Rgb([level, level, level]))
    }

    #[test]
    fn grey_frames_come_back_with_their_brightness() {
        let mut encoder = Encoder::new(&config(64, 48)).unwrap();
        let mut decoder = Decoder::new().unwrap();
        for (pts, level) in [40u8, 120, 200, 90].into_iter().enumerate() {
            let encoded = encoder.encode(&grey(64, 48, level), pts as i64, false).unwrap();
            assert_eq!(encoded.keyframe, pts == 0, "frame {pts}");
            let luma = decoder.decode(&encoded.data).unwrap().expect("a decoded frame");
            assert_eq!((luma.width, luma.height), (64, 48));
            // Limited range: Y = 16 + 219 * level / 255.
            let expected = 16.0 + 219.0 * level as f64 / 255.0;
            assert!(
                (luma.mean() - expected).abs() < 4.0,
                "frame {pts}: {} vs {expected}",
                luma.mean()
            );
        }
    }

    #[test]
    fn a_forced_key_frame_is_a_key_frame() {
        let mut encoder = Encoder::new(&config(32, 32)).unwrap();
        encoder.encode(&grey(32, 32, 50), 0, false).unwrap();
        assert!(!encoder.encode(&grey(32, 32, 60), 1, false).unwrap().keyframe);
        assert!(encoder.encode(&grey(32, 32, 70), 2, true).unwrap().keyframe);
    }

    #[test]
    fn bad_sizes_are_errors_not_panics() {
        assert!(Encoder::new(&config(33, 32)).is_err());
        assert!(Encoder::new(&config(0, 32)).is_err());
        let mut encoder = Encoder::new(&config(32, 32)).unwrap();
        assert!(encoder.encode(&grey(16, 32, 0), 0, false).is_err());
        let mut decoder = Decoder::new().unwrap();
        assert!(decoder.decode(&[1, 2, 3, 4, 5]).is_err());
    }
}
