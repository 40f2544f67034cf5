//! Every wire type of the rigcal pipeline, in one crate.
//!
//! Contract: each type is `#[repr(C)]`, implements iceoryx2's `ZeroCopySend`
//! (so it can live in shared memory and be read by another process without
//! serialization), carries an explicit iceoryx2 type name that includes its
//! version (`rigcal/Corners/v1`), and a `version` field that receivers check
//! with [`WireType::check_version`]. A schema skew therefore fails when a port
//! opens (iceoryx2 refuses a service whose type name, size or alignment
//! differs) and, should a message still get through, when it is read — never
//! as garbage.
//!
//! Key design decision: enums are carried as raw `u32` codes and converted
//! with `TryFrom` on read. A `#[repr(u32)]` Rust enum in shared memory would be
//! undefined behaviour the moment another process writes an unknown value.
//!
//! Frames are the one variable-size type: the pixels travel as a loaned
//! `[u8]` slice and [`FrameHeader`] rides in the iceoryx2 user header, so the
//! only copy is driver buffer -> shared memory.
//!
//! ```
//! use rigcal_messages::{FrameHeader, PixelFormat, WireType, CameraId};
//! let header = FrameHeader::new(7, 1_000, CameraId::new("left").unwrap(), 640, 480, PixelFormat::Gray8);
//! assert_eq!(header.stride, 640);
//! assert_eq!(header.payload_len(), 640 * 480);
//! assert!(header.check_version().is_ok());
//! assert_eq!(FrameHeader::TYPE_NAME, "rigcal/FrameHeader/v1");
//! ```

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

/// The largest board a [`Corners`] message holds (e.g. 16 x 16 inner corners).
pub const MAX_CORNERS: usize = 256;
/// Bytes available for a camera or frame id (UTF-8, no terminator).
pub const ID_CAPACITY: usize = 32;
/// Bytes available for a human-readable error text in [`LiftState`].
pub const TEXT_CAPACITY: usize = 120;

/// Set on the last message of a stream: the source has nothing more to send.
/// Downstream nodes forward it so the solver knows when a recording ended.
pub const FLAG_END_OF_STREAM: u32 = 1;

/// Set on a `CalibrationResult` that is the run's summary (every extrinsic
/// and every method that could not run) rather than one camera's result.
pub const FLAG_SUMMARY: u32 = 2;

/// Set on a `CalibrationResult` that is a running estimate while views
/// come in (the solver's `progress` output, a
/// `rigcal_report::progress::RunningCalibration`), not a result: consumers
/// of results ignore it.
pub const FLAG_PROGRESS: u32 = 8;

/// Set on a [`Corners`] message that carries an *unlabelled grid*: a partial
/// board the detector grew and verified but could not label alone (see
/// [`Corners::unlabelled_grid`]). Its corners are then grid-local and marked
/// `valid = 0`, so a reader that does not know this flag sees no corners at
/// all and can never take them as labels.
pub const FLAG_UNLABELLED_GRID: u32 = 4;
/// With [`FLAG_UNLABELLED_GRID`]: the square whose top-left corner is local
/// `(r, c)` is dark when `r + c` is even (clear: when it is odd).
const FLAG_GRID_DARK_EVEN: u32 = 8;

/// What every wire type declares about itself.
pub trait WireType {
    /// The iceoryx2 type name; includes the version so services of two
    /// different versions never connect.
    const TYPE_NAME: &'static str;
    /// The layout version; bump it on any change of fields or meaning.
    const VERSION: u32;
    /// The version field of this value.
    fn version(&self) -> u32;
    /// Fails when a message of another layout version arrived.
    fn check_version(&self) -> Result<(), VersionMismatch> {
        if self.version() == Self::VERSION {
            Ok(())
        } else {
            Err(VersionMismatch {
                type_name: Self::TYPE_NAME,
                expected: Self::VERSION,
                got: self.version(),
            })
        }
    }
}

/// A message carried another layout version than this build knows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VersionMismatch {
    /// [`WireType::TYPE_NAME`] of the type that was read.
    pub type_name: &'static str,
    /// The layout version this build reads ([`WireType::VERSION`]).
    pub expected: u32,
    /// The version field the message carried.
    pub got: u32,
}

impl fmt::Display for VersionMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "a {} message has layout version {}, but this build reads version {}",
            self.type_name, self.got, self.expected
        )
    }
}

impl std::error::Error for VersionMismatch {}

/// A raw enum code that this build does not know.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownCode {
    /// Which enum the code was meant for, in words (`"pixel format"`).
    pub what: &'static str,
    /// The raw code that was read.
    pub code: u32,
}

impl fmt::Display for UnknownCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown {} code {}", self.what, self.code)
    }
}

impl std::error::Error for UnknownCode {}

macro_rules! wire_type {
    ($ty:ty, $name:literal, $version:literal) => {
        impl WireType for $ty {
            const TYPE_NAME: &'static str = $name;
            const VERSION: u32 = $version;
            fn version(&self) -> u32 {
                self.version
            }
        }
    };
}

macro_rules! code_enum {
    ($(#[$meta:meta])* $name:ident, $what:literal { $($(#[$vmeta:meta])* $variant:ident = $code:literal),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name { $($(#[$vmeta])* $variant),+ }
        impl $name {
            /// The code written on the wire.
            pub const fn code(self) -> u32 { match self { $(Self::$variant => $code),+ } }
        }
        impl TryFrom<u32> for $name {
            type Error = UnknownCode;
            fn try_from(code: u32) -> Result<Self, UnknownCode> {
                match code { $($code => Ok(Self::$variant),)+ _ => Err(UnknownCode { what: $what, code }) }
            }
        }
    };
}

/// A short fixed-capacity UTF-8 id (camera id, frame id) that can live in
/// shared memory.
#[derive(Clone, Copy, PartialEq, Eq, Hash, ZeroCopySend)]
#[type_name("rigcal/ShortId/v1")]
#[repr(C)]
pub struct CameraId {
    len: u32,
    bytes: [u8; ID_CAPACITY],
}

/// An id did not fit or was empty.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadId(
    /// The id as it was given.
    pub String,
);

impl fmt::Display for BadId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "id {:?} must be 1 to {ID_CAPACITY} bytes of UTF-8",
            self.0
        )
    }
}

impl std::error::Error for BadId {}

impl CameraId {
    /// The id `id`; fails when it is empty or longer than [`ID_CAPACITY`]
    /// bytes of UTF-8.
    pub fn new(id: &str) -> Result<Self, BadId> {
        if id.is_empty() || id.len() > ID_CAPACITY {
            return Err(BadId(id.to_string()));
        }
        let mut bytes = [0u8; ID_CAPACITY];
        bytes[..id.len()].copy_from_slice(id.as_bytes());
        Ok(Self {
            len: id.len() as u32,
            bytes,
        })
    }

    /// The id as text; bytes that another process wrote out of range or as
    /// invalid UTF-8 read as `"?"` rather than panicking.
    pub fn as_str(&self) -> &str {
        let len = (self.len as usize).min(ID_CAPACITY);
        core::str::from_utf8(&self.bytes[..len]).unwrap_or("?")
    }
}

impl Default for CameraId {
    fn default() -> Self {
        Self {
            len: 0,
            bytes: [0; ID_CAPACITY],
        }
    }
}

impl fmt::Debug for CameraId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl fmt::Display for CameraId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

code_enum!(
    /// Pixel layout of a [`FrameHeader`]'s payload.
    PixelFormat, "pixel format" {
        /// 8-bit grayscale, one byte per pixel.
        Gray8 = 1,
        /// 8-bit RGB, three bytes per pixel.
        Rgb8 = 2,
        /// 8-bit BGR, three bytes per pixel (OpenCV order).
        Bgr8 = 3,
        /// YUV 4:2:2 packed (Y0 U Y1 V), two bytes per pixel.
        Yuyv = 4,
        /// 16-bit little-endian depth in millimetres, 0 = no measurement.
        Depth16 = 5,
    }
);

impl PixelFormat {
    /// Bytes one pixel takes in the payload (1, 2 or 3).
    pub const fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Gray8 => 1,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Yuyv | Self::Depth16 => 2,
        }
    }

    /// The ROS 2 `sensor_msgs/Image` encoding string.
    pub const fn ros_encoding(self) -> &'static str {
        match self {
            Self::Gray8 => "mono8",
            Self::Rgb8 => "rgb8",
            Self::Bgr8 => "bgr8",
            Self::Yuyv => "yuv422_yuy2",
            Self::Depth16 => "16UC1",
        }
    }

    /// The format of a ROS 2 `sensor_msgs/Image` encoding string; also
    /// accepts the aliases `8UC1`, `yuyv` and `mono16`. `None` for any other.
    pub fn from_ros_encoding(encoding: &str) -> Option<Self> {
        Some(match encoding {
            "mono8" | "8UC1" => Self::Gray8,
            "rgb8" => Self::Rgb8,
            "bgr8" => Self::Bgr8,
            "yuv422_yuy2" | "yuyv" => Self::Yuyv,
            "16UC1" | "mono16" => Self::Depth16,
            _ => return None,
        })
    }
}

/// The header of one camera frame. It travels as the iceoryx2 user header;
/// the pixels are the sample's `[u8]` payload of `stride * height` bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("rigcal/FrameHeader/v1")]
#[repr(C)]
pub struct FrameHeader {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// Raw [`PixelFormat`] code; read it with [`FrameHeader::pixel_format`].
    pub pixel_format: u32,
    /// Per-camera sequence number, starting at 0.
    pub seq: u64,
    /// Capture time, nanoseconds since the Unix epoch (the recorded time in
    /// replay).
    pub stamp_ns: u64,
    /// The camera that took the frame.
    pub camera_id: CameraId,
    /// Image width, pixels (0 on an end-of-stream marker).
    pub width: u32,
    /// Image height, pixels (0 on an end-of-stream marker).
    pub height: u32,
    /// Bytes per row (`width * bytes_per_pixel`, no padding when built with
    /// [`FrameHeader::new`]).
    pub stride: u32,
    /// Bit flags: [`FLAG_END_OF_STREAM`] (bit 0); other bits are 0.
    pub flags: u32,
}
wire_type!(FrameHeader, "rigcal/FrameHeader/v1", 1);

impl FrameHeader {
    /// The header of frame `seq` of `camera_id`, captured at `stamp_ns`
    /// (ns since the Unix epoch), `width` x `height` pixels in `format`,
    /// rows without padding, no flags.
    pub fn new(
        seq: u64,
        stamp_ns: u64,
        camera_id: CameraId,
        width: u32,
        height: u32,
        format: PixelFormat,
    ) -> Self {
        Self {
            version: Self::VERSION,
            pixel_format: format.code(),
            seq,
            stamp_ns,
            camera_id,
            width,
            height,
            // Saturating: a width from outside (a corrupt recording) must
            // not panic here; such a stride fails every payload check.
            stride: width.saturating_mul(format.bytes_per_pixel()),
            flags: 0,
        }
    }

    /// The end-of-stream marker of a camera: no pixels.
    pub fn end_of_stream(seq: u64, stamp_ns: u64, camera_id: CameraId) -> Self {
        Self {
            version: Self::VERSION,
            pixel_format: PixelFormat::Gray8.code(),
            seq,
            stamp_ns,
            camera_id,
            width: 0,
            height: 0,
            stride: 0,
            flags: FLAG_END_OF_STREAM,
        }
    }

    /// The pixel format; an unknown code reads as an error.
    pub fn pixel_format(&self) -> Result<PixelFormat, UnknownCode> {
        PixelFormat::try_from(self.pixel_format)
    }

    /// Whether [`FLAG_END_OF_STREAM`] is set.
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & FLAG_END_OF_STREAM != 0
    }

    /// Bytes of pixel payload this header describes.
    pub fn payload_len(&self) -> usize {
        self.stride as usize * self.height as usize
    }
}

/// One detected corner. `valid == 0` means the corner was not seen.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rigcal/Corner/v1")]
#[repr(C)]
pub struct Corner {
    /// Column, pixels, OpenCV convention (centre of the top-left pixel is (0, 0)).
    pub x: f64,
    /// Row, pixels, same convention as `x`.
    pub y: f64,
    /// Detector's quality score in [0, 1].
    pub quality: f32,
    /// 1 when the corner was seen (then `x`, `y` hold), 0 when not.
    pub valid: u32,
}

/// The corners the detector found in one frame, row-major over the board's
/// inner corners (index = row * cols + col).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rigcal/Corners/v1")]
#[repr(C)]
pub struct Corners {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// The flags of the frame the corners came from ([`FLAG_END_OF_STREAM`],
    /// bit 0, is forwarded).
    pub flags: u32,
    /// Sequence number of the frame the corners came from.
    pub frame_seq: u64,
    /// Capture time of that frame, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// The camera that took the frame.
    pub camera_id: CameraId,
    /// Width of the frame, pixels.
    pub image_width: u32,
    /// Height of the frame, pixels.
    pub image_height: u32,
    /// Inner corners per board row.
    pub board_cols: u32,
    /// Inner corners per board column.
    pub board_rows: u32,
    /// 1 when the whole board was found, 0 otherwise.
    pub found: u32,
    /// 1 when only part of the board was labelled.
    pub partial: u32,
    /// Number of valid corners.
    pub count: u32,
    /// Median 10-90 % edge width across the board's edges, pixels (lower
    /// is sharper, about 1.3 when well focused); 0 when no corner was found.
    pub sharpness: f32,
    /// The corners, row-major; only the first `board_cols * board_rows`
    /// entries are meaningful, read them with [`Corners::points`].
    pub corners: [Corner; MAX_CORNERS],
}
wire_type!(Corners, "rigcal/Corners/v1", 1);

impl Corners {
    /// An empty (board not found) message for the given frame.
    pub fn empty(frame: &FrameHeader, board_cols: u32, board_rows: u32) -> Self {
        Self {
            version: Self::VERSION,
            flags: frame.flags,
            frame_seq: frame.seq,
            stamp_ns: frame.stamp_ns,
            camera_id: frame.camera_id,
            image_width: frame.width,
            image_height: frame.height,
            board_cols,
            board_rows,
            found: 0,
            partial: 0,
            count: 0,
            sharpness: 0.0,
            corners: [Corner::default(); MAX_CORNERS],
        }
    }

    /// Whether [`FLAG_END_OF_STREAM`] is set.
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & FLAG_END_OF_STREAM != 0
    }

    /// The unlabelled grid of a message with [`FLAG_UNLABELLED_GRID`], or
    /// `None` (no flag, or a layout that cannot be one: a corrupt message
    /// reads as "nothing", never panics).
    ///
    /// Layout: `flags` bits 8..16 hold the grid's rows, 16..24 its columns
    /// (at most the board's rows and columns: the grid is stored
    /// untransposed), 24..32 the border evidence of its sides (2 bits each,
    /// top, bottom, left, right: 0 unknown, 1 border, 2 out of image), bit 3
    /// the square parity; corner slot `r * board_cols + c` holds local
    /// corner `(r, c)` (finite `x`, `y`; NaN where none), `valid = 0`.
    pub fn unlabelled_grid(&self) -> Option<GridLayout> {
        if self.flags & FLAG_UNLABELLED_GRID == 0 {
            return None;
        }
        let rows = (self.flags >> 8) & 0xff;
        let cols = (self.flags >> 16) & 0xff;
        if rows == 0 || cols == 0 || rows > self.board_rows || cols > self.board_cols {
            return None;
        }
        let n = (self.board_cols as usize).saturating_mul(self.board_rows as usize);
        if n > MAX_CORNERS {
            return None;
        }
        let s = (self.flags >> 24) & 0xff;
        let mut corners = Vec::with_capacity((rows * cols) as usize);
        for r in 0..rows as usize {
            for c in 0..cols as usize {
                let k = &self.corners[r * self.board_cols as usize + c];
                corners.push((k.x.is_finite() && k.y.is_finite()).then_some((k.x, k.y)));
            }
        }
        Some(GridLayout {
            rows,
            cols,
            dark_even: self.flags & FLAG_GRID_DARK_EVEN != 0,
            sides: [s & 3, (s >> 2) & 3, (s >> 4) & 3, (s >> 6) & 3].map(|x| x as u8),
            corners,
        })
    }

    /// Puts an unlabelled grid into this message (see
    /// [`Corners::unlabelled_grid`]): sets the flags, clears `found` and
    /// `partial`. Returns false (and leaves the message as it was) when the
    /// grid does not fit the board. `count` stays 0: no corner is labelled.
    pub fn set_unlabelled_grid(&mut self, grid: &GridLayout) -> bool {
        let n = (self.board_cols as usize).saturating_mul(self.board_rows as usize);
        if grid.rows == 0
            || grid.cols == 0
            || grid.rows > self.board_rows
            || grid.cols > self.board_cols
            || grid.rows > 255
            || grid.cols > 255
            || n > MAX_CORNERS
            || grid.corners.len() != (grid.rows * grid.cols) as usize
        {
            return false;
        }
        for (k, slot) in self.corners[..n].iter_mut().enumerate() {
            let (r, c) = (k / self.board_cols as usize, k % self.board_cols as usize);
            let p = (r < grid.rows as usize && c < grid.cols as usize)
                .then(|| grid.corners[r * grid.cols as usize + c])
                .flatten()
                .filter(|(x, y)| x.is_finite() && y.is_finite());
            *slot = match p {
                Some((x, y)) => Corner {
                    x,
                    y,
                    quality: 0.0,
                    valid: 0,
                },
                None => Corner {
                    x: f64::NAN,
                    y: f64::NAN,
                    quality: 0.0,
                    valid: 0,
                },
            };
        }
        let sides = grid
            .sides
            .iter()
            .enumerate()
            .fold(0u32, |acc, (i, &c)| acc | (((c & 3) as u32) << (2 * i)));
        self.flags = (self.flags & (FLAG_END_OF_STREAM | 0b11))
            | FLAG_UNLABELLED_GRID
            | if grid.dark_even {
                FLAG_GRID_DARK_EVEN
            } else {
                0
            }
            | (grid.rows << 8)
            | (grid.cols << 16)
            | (sides << 24);
        // No corner is valid (labelled): a reader without the flag sees none.
        self.found = 0;
        self.partial = 0;
        self.count = 0;
        true
    }

    /// The board's corners, `None` where not seen; empty when the board size
    /// is out of range (a corrupt message reads as "nothing", never panics).
    pub fn points(&self) -> Vec<Option<(f64, f64)>> {
        let n = (self.board_cols as usize).saturating_mul(self.board_rows as usize);
        if n > MAX_CORNERS {
            return Vec::new();
        }
        self.corners[..n]
            .iter()
            .map(|c| (c.valid != 0).then_some((c.x, c.y)))
            .collect()
    }
}

/// An unlabelled grid as [`Corners`] carries it ([`FLAG_UNLABELLED_GRID`]):
/// the detector crate's `UnlabelledGrid` without the detector.
#[derive(Debug, Clone, PartialEq)]
pub struct GridLayout {
    /// Grid rows (at most the board's rows).
    pub rows: u32,
    /// Grid columns (at most the board's columns).
    pub cols: u32,
    /// The square whose top-left corner is local `(0, 0)` is dark.
    pub dark_even: bool,
    /// Border evidence of the top, bottom, left and right sides: 0 unknown,
    /// 1 border (the board ends there), 2 out of image.
    pub sides: [u8; 4],
    /// `rows * cols` local corners, row-major, `None` where none.
    pub corners: Vec<Option<(f64, f64)>>,
}

code_enum!(
    /// The frame a [`Pose`] is expressed in.
    PoseFrame, "pose frame" {
        /// The localization map (drift-free, may jump).
        Map = 1,
        /// The wheel-odometry frame (smooth, drifts).
        Odom = 2,
        /// A simulator's ground truth in the map frame (only simulated
        /// cameras read it; the solver never uses it).
        Truth = 3,
    }
);

/// A robot base pose: `frame_from_base`, position in metres, quaternion
/// (x, y, z, w), 6x6 row-major covariance over (x, y, z, roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rigcal/Pose/v1")]
#[repr(C)]
pub struct Pose {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// Raw [`PoseFrame`] code; read it with [`Pose::frame`].
    pub frame: u32,
    /// Sequence number of this pose stream.
    pub seq: u64,
    /// Time of the pose, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Position of the base in `frame`, metres (x, y, z).
    pub position: [f64; 3],
    /// Orientation of the base in `frame`, unit quaternion (x, y, z, w).
    pub orientation_xyzw: [f64; 4],
    /// 6x6 row-major covariance over (x, y, z, roll, pitch, yaw): m² for
    /// the position block, rad² for the rotation block.
    pub covariance: [f64; 36],
}
wire_type!(Pose, "rigcal/Pose/v1", 1);

impl Pose {
    /// The frame the pose is in; an unknown code reads as an error.
    pub fn frame(&self) -> Result<PoseFrame, UnknownCode> {
        PoseFrame::try_from(self.frame)
    }
}

code_enum!(
    /// What the lift is doing.
    LiftMotion, "lift motion" {
        /// At rest at `height_mm`.
        Idle = 1,
        /// Travelling; `height_mm` is the current height.
        Moving = 2,
        /// Stopped on an error; `last_error` says which.
        Fault = 3,
    }
);

/// State of the calibration rig's lift.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rigcal/LiftState/v1")]
#[repr(C)]
pub struct LiftState {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// Raw [`LiftMotion`] code; read it with [`LiftState::motion`].
    pub motion: u32,
    /// Sequence number of the lift-state stream.
    pub seq: u64,
    /// Time of the state, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Lift height, millimetres.
    pub height_mm: f64,
    /// Length of `last_error` in bytes; 0 when there is none.
    pub last_error_len: u32,
    /// The last error as UTF-8 bytes (the first `last_error_len` count);
    /// read it with [`LiftState::last_error`].
    pub last_error: [u8; TEXT_CAPACITY],
}
wire_type!(LiftState, "rigcal/LiftState/v1", 1);

impl LiftState {
    /// What the lift is doing; an unknown code reads as an error.
    pub fn motion(&self) -> Result<LiftMotion, UnknownCode> {
        LiftMotion::try_from(self.motion)
    }

    /// The last error text, `None` when there is none; invalid UTF-8 reads
    /// as `"?"` and an out-of-range length is clamped, never a panic.
    pub fn last_error(&self) -> Option<&str> {
        let len = (self.last_error_len as usize).min(TEXT_CAPACITY);
        (len > 0).then(|| core::str::from_utf8(&self.last_error[..len]).unwrap_or("?"))
    }
}

code_enum!(
    /// What a [`Command`] asks for.
    CommandKind, "command kind" {
        /// Take the next frame of every camera as a calibration view.
        CaptureNow = 1,
        /// Move the lift to `lift_height_mm`.
        LiftTo = 2,
        /// Drive to waypoint `waypoint` at (`x`, `y`, `yaw`) in the map.
        GoToWaypoint = 3,
        /// Stop the lift where it is (a fault, Ctrl-C, an abort).
        LiftStop = 4,
        /// The frames of the last [`CommandKind::CaptureNow`] are not a view
        /// (blurred, the robot moved, the board was not found): the solver
        /// drops the corners stamped since that capture.
        RejectCapture = 5,
        /// The procedure is over: sources end their streams, so the solver
        /// solves.
        Finish = 6,
    }
);

/// A command of the sequencer.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rigcal/Command/v1")]
#[repr(C)]
pub struct Command {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// Raw [`CommandKind`] code; read it with [`Command::kind`].
    pub kind: u32,
    /// Sequence number of the command stream.
    pub seq: u64,
    /// Time the command was issued, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Target lift height, millimetres ([`CommandKind::LiftTo`]).
    pub lift_height_mm: f64,
    /// Waypoint number ([`CommandKind::GoToWaypoint`]).
    pub waypoint: u32,
    /// Padding to keep the `f64`s aligned; write 0.
    pub _reserved: u32,
    /// Waypoint x in the map, metres ([`CommandKind::GoToWaypoint`]).
    pub x: f64,
    /// Waypoint y in the map, metres ([`CommandKind::GoToWaypoint`]).
    pub y: f64,
    /// Heading at the waypoint in the map, radians ([`CommandKind::GoToWaypoint`]).
    pub yaw: f64,
}
wire_type!(Command, "rigcal/Command/v1", 1);

impl Command {
    /// A command of `kind` with its stream's `seq` and `stamp_ns`; the
    /// kind's own fields (height, waypoint, pose) are 0 until set.
    pub fn new(kind: CommandKind, seq: u64, stamp_ns: u64) -> Self {
        Self {
            version: Self::VERSION,
            kind: kind.code(),
            seq,
            stamp_ns,
            lift_height_mm: 0.0,
            waypoint: 0,
            _reserved: 0,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        }
    }

    /// What the command asks for; an unknown code reads as an error.
    pub fn kind(&self) -> Result<CommandKind, UnknownCode> {
        CommandKind::try_from(self.kind)
    }
}

code_enum!(
    /// Encoding of a [`ResultHeader`]'s payload.
    ResultEncoding, "result encoding" {
        /// UTF-8 JSON (the `calibration.json` document).
        Json = 1,
        /// ROS 2 CDR serialization.
        Cdr = 2,
    }
);

/// Header of a calibration result. The structured result (the
/// `calibration.json` document) is serialized once, at the solver, into the
/// sample's `[u8]` payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("rigcal/ResultHeader/v1")]
#[repr(C)]
pub struct ResultHeader {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// Raw [`ResultEncoding`] code; read it with [`ResultHeader::encoding`].
    pub encoding: u32,
    /// Sequence number of the result stream.
    pub seq: u64,
    /// Stamp of the last input that went into the result, nanoseconds since
    /// the Unix epoch.
    pub stamp_ns: u64,
    /// The camera the result is for.
    pub camera_id: CameraId,
    /// Bit flags: [`FLAG_END_OF_STREAM`] (bit 0), [`FLAG_SUMMARY`] (bit 1,
    /// the run's summary rather than one camera's result), [`FLAG_PROGRESS`]
    /// (bit 3, a running estimate).
    pub flags: u32,
    /// 1 when the solve succeeded; 0 when the payload holds the error text.
    pub ok: u32,
}
wire_type!(ResultHeader, "rigcal/ResultHeader/v1", 1);

impl ResultHeader {
    /// The payload's encoding; an unknown code reads as an error.
    pub fn encoding(&self) -> Result<ResultEncoding, UnknownCode> {
        ResultEncoding::try_from(self.encoding)
    }
    /// Whether [`FLAG_END_OF_STREAM`] is set.
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & FLAG_END_OF_STREAM != 0
    }
    /// Whether [`FLAG_PROGRESS`] is set: a running estimate, not a result.
    pub fn is_progress(&self) -> bool {
        self.flags & FLAG_PROGRESS != 0
    }
}

/// A consumer's acknowledgement that it has durably handled the message
/// `seq` of `camera_id` (the solver sends it after journaling a view). Replay
/// in lockstep mode waits for it before sending the next frame, which makes a
/// run deterministic and lets a restarted stage lose nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("rigcal/Ack/v1")]
#[repr(C)]
pub struct Ack {
    /// Layout version, [`WireType::VERSION`] when written by this build.
    pub version: u32,
    /// Bits 8..16: the [`AckStream`] code (read it with [`Ack::stream`]);
    /// the other bits are the acknowledged message's flags
    /// ([`FLAG_END_OF_STREAM`], bit 0).
    pub flags: u32,
    /// Sequence number of the acknowledged message (for frames and corners,
    /// the frame's `seq`).
    pub seq: u64,
    /// The camera for [`AckStream::Frame`]; empty for the other streams.
    pub camera_id: CameraId,
}
wire_type!(Ack, "rigcal/Ack/v1", 1);

code_enum!(
    /// Which stream an [`Ack`] acknowledges (kept in bits 8..16 of its
    /// `flags`): frames and corners are keyed by camera and frame sequence,
    /// the others by their own sequence number.
    AckStream, "ack stream" {
        /// A camera's frame or its corners (`camera_id` is the camera).
        Frame = 0,
        /// A localization pose (`Pose` in the `map` frame).
        PoseMap = 1,
        /// A wheel-odometry pose (`odom` frame).
        PoseOdom = 2,
        /// A [`LiftState`].
        Lift = 3,
        /// A sequencer [`Command`].
        Command = 4,
    }
);

impl Ack {
    /// The acknowledgement of message `seq` of `stream` (`camera_id` names
    /// the camera for [`AckStream::Frame`], and is empty otherwise).
    pub fn new(stream: AckStream, camera_id: CameraId, seq: u64, flags: u32) -> Self {
        Self {
            version: Self::VERSION,
            flags: (flags & !0xff00) | (stream.code() << 8),
            seq,
            camera_id,
        }
    }

    /// The stream acknowledged; an unknown code reads as an error.
    pub fn stream(&self) -> Result<AckStream, UnknownCode> {
        AckStream::try_from((self.flags >> 8) & 0xff)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    #[test]
    fn type_names_carry_versions() {
        assert_eq!(unsafe { Corners::type_name() }, Corners::TYPE_NAME);
        assert_eq!(unsafe { FrameHeader::type_name() }, FrameHeader::TYPE_NAME);
        assert_eq!(unsafe { Pose::type_name() }, Pose::TYPE_NAME);
        assert_eq!(unsafe { LiftState::type_name() }, LiftState::TYPE_NAME);
        assert_eq!(unsafe { Command::type_name() }, Command::TYPE_NAME);
        assert_eq!(
            unsafe { ResultHeader::type_name() },
            ResultHeader::TYPE_NAME
        );
        assert_eq!(unsafe { Ack::type_name() }, Ack::TYPE_NAME);
        for name in [
            FrameHeader::TYPE_NAME,
            Corners::TYPE_NAME,
            Pose::TYPE_NAME,
            LiftState::TYPE_NAME,
            Command::TYPE_NAME,
            ResultHeader::TYPE_NAME,
            Ack::TYPE_NAME,
        ] {
            assert!(
                name.starts_with("rigcal/") && name.ends_with("/v1"),
                "{name}"
            );
        }
    }

    #[test]
    fn version_skew_is_an_error_not_garbage() {
        let mut h = FrameHeader::new(
            0,
            0,
            CameraId::new("c").unwrap(),
            4,
            2,
            PixelFormat::Depth16,
        );
        assert_eq!(h.payload_len(), 16);
        h.version = 2;
        let err = h.check_version().unwrap_err();
        assert!(err.to_string().contains("rigcal/FrameHeader/v1"));
        h.pixel_format = 99;
        assert!(h.pixel_format().is_err());
    }

    #[test]
    fn ids_are_bounded_and_never_panic() {
        assert!(CameraId::new("").is_err());
        assert!(CameraId::new(&"x".repeat(33)).is_err());
        let mut id = CameraId::new("left").unwrap();
        assert_eq!(id.as_str(), "left");
        id.len = 1000; // as if another process wrote garbage
        assert_eq!(id.as_str().len(), ID_CAPACITY.min(id.as_str().len()));
    }

    #[test]
    fn corrupt_board_size_reads_as_nothing() {
        let h = FrameHeader::new(
            3,
            9,
            CameraId::new("c").unwrap(),
            10,
            10,
            PixelFormat::Gray8,
        );
        let mut c = Corners::empty(&h, 9, 6);
        c.corners[0] = Corner {
            x: 1.0,
            y: 2.0,
            quality: 1.0,
            valid: 1,
        };
        assert_eq!(c.points().len(), 54);
        assert_eq!(c.points()[0], Some((1.0, 2.0)));
        c.board_cols = u32::MAX;
        assert!(c.points().is_empty());
    }

    #[test]
    fn pixel_formats_round_trip_through_ros_encodings() {
        for f in [
            PixelFormat::Gray8,
            PixelFormat::Rgb8,
            PixelFormat::Bgr8,
            PixelFormat::Yuyv,
            PixelFormat::Depth16,
        ] {
            assert_eq!(PixelFormat::from_ros_encoding(f.ros_encoding()), Some(f));
            assert_eq!(PixelFormat::try_from(f.code()), Ok(f));
        }
    }

    #[test]
    fn an_unlabelled_grid_round_trips_and_is_invisible_without_the_flag() {
        let h = FrameHeader::new(
            3,
            7,
            CameraId::new("rgb").unwrap(),
            1280,
            720,
            PixelFormat::Rgb8,
        );
        let mut c = Corners::empty(&h, 9, 6);
        let corners: Vec<Option<(f64, f64)>> = (0..4 * 6)
            .map(|k| (k != 5).then_some((10.0 + k as f64, 20.0)))
            .collect();
        let grid = GridLayout {
            rows: 4,
            cols: 6,
            dark_even: true,
            sides: [1, 2, 0, 1],
            corners,
        };
        assert!(c.set_unlabelled_grid(&grid));
        assert_eq!(c.unlabelled_grid(), Some(grid.clone()));
        // Not one corner is a label; the end-of-stream bit is untouched.
        assert!(c.points().iter().all(Option::is_none));
        assert_eq!((c.found, c.partial, c.count), (0, 0, 0));
        assert!(!c.is_end_of_stream());
        // A grid that does not fit the board is refused and changes nothing.
        let mut d = Corners::empty(&h, 9, 6);
        let big = GridLayout {
            rows: 7,
            corners: vec![None; 7 * 6],
            ..grid
        };
        assert!(!d.set_unlabelled_grid(&big));
        assert_eq!(d.unlabelled_grid(), None);
        // A corrupt layout reads as no grid.
        d.flags = FLAG_UNLABELLED_GRID | (9 << 8) | (3 << 16);
        assert_eq!(d.unlabelled_grid(), None);
    }
}
