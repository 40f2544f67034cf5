//! `ros2msg` schema texts, in the concatenated form ros2 bag and Foxglove
//! use (dependencies after `===` separators with `MSG: pkg/Type` headers).

/// A message type as MCAP's `ros2msg` schema encoding carries it.
#[derive(Debug, PartialEq, Eq)]
pub struct RosSchema {
    /// The ROS 2 type name (`sensor_msgs/msg/Image`): the MCAP schema name.
    pub name: &'static str,
    /// The `.msg` text with its dependencies appended.
    pub text: &'static str,
}

macro_rules! deps {
    () => {
        "================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    };
}

/// A raw frame (`sensor_msgs/msg/Image`).
pub static IMAGE: RosSchema = RosSchema {
    name: "sensor_msgs/msg/Image",
    text: concat!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
        deps!()
    ),
};

/// An encoded image as image_transport's `compressed` plugin publishes
/// it (`format` "jpeg" or "png").
pub static COMPRESSED_IMAGE: RosSchema = RosSchema {
    name: "sensor_msgs/msg/CompressedImage",
    text: concat!(
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        deps!()
    ),
};

/// The corners found in one frame (`rigcal_msgs/msg/Corners`).
pub static CORNERS: RosSchema = RosSchema {
    name: "rigcal_msgs/msg/Corners",
    text: concat!(
        "# Chessboard corners found in one frame, row-major over the inner corners.\n",
        "std_msgs/Header header\nuint64 frame_seq\nuint32 image_width\nuint32 image_height\nuint32 board_cols\nuint32 board_rows\n",
        "bool found\nbool partial\nuint32 count\nfloat32 sharpness\nrigcal_msgs/Corner[] corners\n",
        "================================================================================\nMSG: rigcal_msgs/Corner\nfloat64 x\nfloat64 y\nfloat32 quality\nbool valid\n",
        deps!()
    ),
};

/// A base pose (`nav_msgs/msg/Odometry`; rigcal writes a zero twist).
pub static ODOMETRY: RosSchema = RosSchema {
    name: "nav_msgs/msg/Odometry",
    text: concat!(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        "================================================================================\nMSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n",
        "================================================================================\nMSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        "================================================================================\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
        "================================================================================\nMSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
        "================================================================================\nMSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n",
        "================================================================================\nMSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
        "================================================================================\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
        deps!()
    ),
};

/// The lift's state (`rigcal_msgs/msg/LiftState`).
pub static LIFT_STATE: RosSchema = RosSchema {
    name: "rigcal_msgs/msg/LiftState",
    text: concat!(
        "# motion: 1 idle, 2 moving, 3 fault\nstd_msgs/Header header\nuint64 seq\nfloat64 height_mm\nuint8 motion\nstring last_error\n",
        deps!()
    ),
};

/// A sequencer command (`rigcal_msgs/msg/Command`).
pub static COMMAND: RosSchema = RosSchema {
    name: "rigcal_msgs/msg/Command",
    text: concat!(
        "# kind: 1 capture now, 2 lift to height, 3 go to waypoint, 4 stop the lift,\n# 5 reject the last capture, 6 the procedure is over\nstd_msgs/Header header\nuint64 seq\nuint8 kind\nfloat64 lift_height_mm\nuint32 waypoint\nfloat64 x\nfloat64 y\nfloat64 yaw\n",
        deps!()
    ),
};

/// A consumer's acknowledgement (`rigcal_msgs/msg/Ack`).
pub static ACK: RosSchema = RosSchema {
    name: "rigcal_msgs/msg/Ack",
    text: "string camera_id\nuint64 seq\nuint32 flags\n",
};

/// A camera's result or the session summary (`rigcal_msgs/msg/CalibrationResult`).
pub static CALIBRATION_RESULT: RosSchema = RosSchema {
    name: "rigcal_msgs/msg/CalibrationResult",
    text: concat!(
        "# The calibration.json document of one camera (ok = false: the error text).\n# flags: 2 = the session summary (summary.json), not a camera's result.\nstd_msgs/Header header\nuint64 seq\nbool ok\nstring encoding\nuint8[] document\nuint32 flags\n",
        deps!()
    ),
};

/// `sensor_msgs/msg/CameraInfo`, for the ROS 2 bridge and recordings of
/// results that ROS tools should understand.
pub static CAMERA_INFO: RosSchema = RosSchema {
    name: "sensor_msgs/msg/CameraInfo",
    text: concat!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
        "================================================================================\nMSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        deps!()
    ),
};

/// Transforms (`tf2_msgs/msg/TFMessage`), as `/tf` and `/tf_static` carry
/// them.
pub static TF_MESSAGE: RosSchema = RosSchema {
    name: "tf2_msgs/msg/TFMessage",
    text: concat!(
        "geometry_msgs/TransformStamped[] transforms\n",
        "================================================================================\nMSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
        "================================================================================\nMSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        "================================================================================\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
        "================================================================================\nMSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
        deps!()
    ),
};
