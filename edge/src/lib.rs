//! ClickBAIT edge library: everything that runs on the drone, and the offline
//! tools built from the same code.
//!
//! - [`sequence`]: sequence folders (the contract's on-disk video format);
//! - [`geometry`]: boxes and IoU;
//! - [`metrics`]: VOC07 AP and the paper's training-benefit metrics;
//! - [`scenario`]: the procedural aerial renderer (ToOT scenarios and
//!   pretraining data);
//! - [`track`]: the `Tracker` interface and Median Flow;
//! - [`detect`]: the SSD detector; [`train`]: its training and checkpoints;
//! - [`segment`]: the click segmenter;
//! - [`engine`]: the ToOT state machine (click -> box -> tracker -> rounds),
//!   on a live stream too (frame ring, training on a worker thread);
//! - [`source`]: live frame sources (scenario, folder, RTSP camera) with frame ids;
//! - [`serve`]: the live edge server (pipeline threads, gRPC API);
//! - [`models`]: where the weights come from (a folder, or built in);
//! - [`toot`]: the ToOT benchmark (strategies, scripted user, runs, figures);
//! - [`file_error`]: the error type of weights, checkpoints and datasets;
//! - [`kernels`]: fast CPU ops (convolution, pooling, Adam) for candle;
//! - [`resize`]: image scaling (bilinear, SIMD) for every resolution change;
//! - [`stream`]: WebRTC video to viewers (VP8 track, overlays on a data channel).

pub mod detect;
pub mod engine;
pub mod file_error;
pub mod geometry;
pub mod kernels;
pub mod metrics;
pub mod models;
pub mod resize;
pub mod scenario;
pub mod segment;
pub mod sequence;
pub mod serve;
pub mod source;
pub mod stream;
pub mod toot;
pub mod track;
pub mod train;
