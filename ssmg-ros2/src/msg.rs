//! The ROS 2 messages ssmg reads and writes, field for field as their `.msg` files (ROS 2
//! Jazzy) say, and their plain CDR encoding: XCDR1, little-endian, behind the 4-byte
//! encapsulation header `00 01 00 00`, as rosbag2 stores them and DDS carries them.
//!
//! The Rust names follow the ROS names; a field named `type` is `kind` here and is
//! renamed on the wire. Fixed-size arrays are arrays (`float64[9] k` is `[f64; 9]`),
//! unbounded ones `Vec`s; `uint8[]` is [`Bytes`], encoded as one length and a block.

use serde::de::{self, DeserializeOwned, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::Ros2Error;

/// A message type with its ROS name.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// The ROS name, `sensor_msgs/msg/Image`: the schema name rosbag2 stores.
    const NAME: &'static str;

    /// The DDS type name, `sensor_msgs::msg::dds_::Image_`.
    fn dds_type_name() -> String {
        let mut parts = Self::NAME.split('/');
        let (pkg, _, ty) = (parts.next(), parts.next(), parts.next());
        format!(
            "{}::msg::dds_::{}_",
            pkg.unwrap_or_default(),
            ty.unwrap_or_default()
        )
    }
}

/// The encapsulation header of little-endian plain CDR (XCDR1).
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The header and CDR bytes of a message.
pub fn encode<M: RosMessage>(message: &M) -> Result<Vec<u8>, Ros2Error> {
    let body = cdr_encoding::to_vec::<M, byteorder::LittleEndian>(message)
        .map_err(|e| Ros2Error::Encode(format!("{}: {e}", M::NAME)))?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message from its header and CDR bytes. Little-endian plain CDR only; any other
/// encapsulation, a short buffer or bytes that do not decode are [`Ros2Error::Decode`].
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M, Ros2Error> {
    let err = |why: String| Ros2Error::Decode {
        type_name: M::NAME,
        why,
    };
    let Some((head, body)) = bytes.split_first_chunk::<4>() else {
        return Err(err(format!(
            "{} bytes, shorter than the header",
            bytes.len()
        )));
    };
    match head {
        [0x00, 0x01, _, _] => {}
        [0x00, 0x00, _, _] => return Err(err("big-endian CDR is not supported".into())),
        _ => {
            return Err(err(format!(
                "encapsulation {head:02x?} is not plain CDR (XCDR2 and others are not read)"
            )));
        }
    }
    cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body)
        .map(|(m, _)| m)
        .map_err(|e| err(e.to_string()))
}

/// `uint8[]`: one length and a block of bytes (not one element at a time). A block
/// longer than [`MAX_BYTES`] is refused as it is decoded, before it is copied.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Bytes(pub Vec<u8>);

/// Longest `uint8[]` decoded: 256 MiB (a 4096 x 4096 `32FC1` image is 64 MiB).
pub const MAX_BYTES: usize = 256 << 20;

fn too_long<E: de::Error>(n: usize) -> E {
    E::custom(format!(
        "a byte array of {n} bytes, more than the limit of {MAX_BYTES}"
    ))
}

impl Serialize for Bytes {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de> Deserialize<'de> for Bytes {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Bytes;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a byte sequence")
            }
            fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Bytes, E> {
                if v.len() > MAX_BYTES {
                    return Err(too_long(v.len()));
                }
                Ok(Bytes(v.to_vec()))
            }
            fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> Result<Bytes, E> {
                if v.len() > MAX_BYTES {
                    return Err(too_long(v.len()));
                }
                Ok(Bytes(v))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Bytes, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 24));
                while let Some(b) = seq.next_element()? {
                    if out.len() >= MAX_BYTES {
                        return Err(too_long(out.len() + 1));
                    }
                    out.push(b);
                }
                Ok(Bytes(out))
            }
        }
        d.deserialize_bytes(V)
    }
}

/// The length of a `uint8[]` read without its bytes (for [`ImageHead`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ByteCount(pub usize);

impl Serialize for ByteCount {
    /// As that many zero bytes: a head encodes as an image of blank pixels.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&vec![0; self.0.min(MAX_BYTES)])
    }
}

impl<'de> Deserialize<'de> for ByteCount {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ByteCount;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a byte sequence")
            }
            fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<ByteCount, E> {
                Ok(ByteCount(v.len()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ByteCount, A::Error> {
                let mut n = 0;
                while seq.next_element::<u8>()?.is_some() {
                    n += 1;
                }
                Ok(ByteCount(n))
            }
        }
        d.deserialize_bytes(V)
    }
}

/// `float64[36]`: a 6 x 6 covariance, row-major (serde's arrays stop at 32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

macro_rules! message {
    ($(#[$doc:meta])* $name:ident = $ros:literal { $($(#[$fattr:meta])* $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            $($(#[$fattr])* pub $field: $ty,)*
        }
        impl RosMessage for $name {
            const NAME: &'static str = $ros;
        }
    };
}

message!(
    /// `builtin_interfaces/Time`.
    Time = "builtin_interfaces/msg/Time" {
        /// Seconds.
        sec: i32,
        /// Nanoseconds, below 1e9.
        nanosec: u32,
    }
);

impl Time {
    /// Seconds as a float.
    pub fn seconds(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }

    /// A stamp from seconds (clamped to the `i32` range).
    pub fn from_seconds(s: f64) -> Self {
        let s = if s.is_finite() { s } else { 0.0 };
        let sec = s.floor().clamp(f64::from(i32::MIN), f64::from(i32::MAX));
        let nanosec = (((s - sec) * 1e9).round() as u32).min(999_999_999);
        Self {
            sec: sec as i32,
            nanosec,
        }
    }
}

message!(
    /// `builtin_interfaces/Duration`.
    Duration = "builtin_interfaces/msg/Duration" {
        /// Seconds.
        sec: i32,
        /// Nanoseconds.
        nanosec: u32,
    }
);

message!(
    /// `std_msgs/Header`.
    Header = "std_msgs/msg/Header" {
        /// When.
        stamp: Time,
        /// In which frame.
        frame_id: String,
    }
);

message!(
    /// `std_msgs/String`.
    StringMsg = "std_msgs/msg/String" {
        /// The text.
        data: String,
    }
);

message!(
    /// `std_msgs/ColorRGBA`.
    ColorRgba = "std_msgs/msg/ColorRGBA" {
        /// Red, 0 to 1.
        r: f32,
        /// Green.
        g: f32,
        /// Blue.
        b: f32,
        /// Opacity.
        a: f32,
    }
);

message!(
    /// `sensor_msgs/Image`.
    Image = "sensor_msgs/msg/Image" {
        /// Stamp and camera frame.
        header: Header,
        /// Rows.
        height: u32,
        /// Columns.
        width: u32,
        /// `rgb8`, `bgr8`, `16UC1`, `32FC1`, ...
        encoding: String,
        /// Byte order of multi-byte pixels.
        is_bigendian: u8,
        /// Bytes per row.
        step: u32,
        /// `step * height` bytes.
        data: Bytes,
    }
);

message!(
    /// A `sensor_msgs/Image` read without its pixels: the header, the sizes and how
    /// many bytes of data there are (to check an image's layout without copying it).
    ImageHead = "sensor_msgs/msg/Image" {
        /// Stamp and camera frame.
        header: Header,
        /// Rows.
        height: u32,
        /// Columns.
        width: u32,
        /// `rgb8`, `bgr8`, `16UC1`, `32FC1`, ...
        encoding: String,
        /// Byte order of multi-byte pixels.
        is_bigendian: u8,
        /// Bytes per row.
        step: u32,
        /// How many bytes of data.
        data: ByteCount,
    }
);

message!(
    /// `sensor_msgs/RegionOfInterest`.
    RegionOfInterest = "sensor_msgs/msg/RegionOfInterest" {
        /// First column.
        x_offset: u32,
        /// First row.
        y_offset: u32,
        /// Rows.
        height: u32,
        /// Columns.
        width: u32,
        /// Whether to rectify.
        do_rectify: bool,
    }
);

message!(
    /// `sensor_msgs/CameraInfo`.
    CameraInfo = "sensor_msgs/msg/CameraInfo" {
        /// Stamp and camera frame.
        header: Header,
        /// Rows.
        height: u32,
        /// Columns.
        width: u32,
        /// `plumb_bob`, ...
        distortion_model: String,
        /// Distortion coefficients.
        d: Vec<f64>,
        /// Intrinsics, row-major 3 x 3.
        k: [f64; 9],
        /// Rectification, 3 x 3.
        r: [f64; 9],
        /// Projection, 3 x 4.
        p: [f64; 12],
        /// Horizontal binning.
        binning_x: u32,
        /// Vertical binning.
        binning_y: u32,
        /// Region of interest.
        roi: RegionOfInterest,
    }
);

message!(
    /// `geometry_msgs/Point`.
    Point = "geometry_msgs/msg/Point" {
        /// Metres.
        x: f64,
        /// Metres.
        y: f64,
        /// Metres.
        z: f64,
    }
);

message!(
    /// `geometry_msgs/Vector3`.
    Vector3 = "geometry_msgs/msg/Vector3" {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
    }
);

message!(
    /// `geometry_msgs/Quaternion`.
    Quaternion = "geometry_msgs/msg/Quaternion" {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
        /// w.
        w: f64,
    }
);

message!(
    /// `geometry_msgs/Pose`.
    Pose = "geometry_msgs/msg/Pose" {
        /// Position.
        position: Point,
        /// Orientation.
        orientation: Quaternion,
    }
);

message!(
    /// `geometry_msgs/PoseWithCovariance`.
    PoseWithCovariance = "geometry_msgs/msg/PoseWithCovariance" {
        /// The pose.
        pose: Pose,
        /// Row-major 6 x 6 (x, y, z, rotations about x, y, z).
        covariance: Covariance,
    }
);

message!(
    /// `geometry_msgs/Twist`.
    Twist = "geometry_msgs/msg/Twist" {
        /// m/s.
        linear: Vector3,
        /// rad/s.
        angular: Vector3,
    }
);

message!(
    /// `geometry_msgs/TwistWithCovariance`.
    TwistWithCovariance = "geometry_msgs/msg/TwistWithCovariance" {
        /// The twist.
        twist: Twist,
        /// Row-major 6 x 6.
        covariance: Covariance,
    }
);

message!(
    /// `geometry_msgs/PoseStamped`.
    PoseStamped = "geometry_msgs/msg/PoseStamped" {
        /// Stamp and frame.
        header: Header,
        /// The pose.
        pose: Pose,
    }
);

message!(
    /// `geometry_msgs/Transform`.
    Transform = "geometry_msgs/msg/Transform" {
        /// Metres.
        translation: Vector3,
        /// Rotation.
        rotation: Quaternion,
    }
);

message!(
    /// `geometry_msgs/TransformStamped`: `header.frame_id` from `child_frame_id`.
    TransformStamped = "geometry_msgs/msg/TransformStamped" {
        /// Stamp and parent frame.
        header: Header,
        /// The child frame.
        child_frame_id: String,
        /// Parent from child.
        transform: Transform,
    }
);

message!(
    /// `tf2_msgs/TFMessage`.
    TfMessage = "tf2_msgs/msg/TFMessage" {
        /// The transforms.
        transforms: Vec<TransformStamped>,
    }
);

message!(
    /// `nav_msgs/Odometry`.
    Odometry = "nav_msgs/msg/Odometry" {
        /// Stamp and the odometry frame.
        header: Header,
        /// The base frame.
        child_frame_id: String,
        /// The base in `header.frame_id`.
        pose: PoseWithCovariance,
        /// Its velocity, in `child_frame_id`.
        twist: TwistWithCovariance,
    }
);

message!(
    /// `nav_msgs/MapMetaData`.
    MapMetaData = "nav_msgs/msg/MapMetaData" {
        /// When the map was loaded.
        map_load_time: Time,
        /// Metres per cell.
        resolution: f32,
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Cell (0, 0)'s corner in the map frame.
        origin: Pose,
    }
);

message!(
    /// `nav_msgs/OccupancyGrid`.
    OccupancyGrid = "nav_msgs/msg/OccupancyGrid" {
        /// Stamp and frame.
        header: Header,
        /// Geometry.
        info: MapMetaData,
        /// Row-major, row 0 at the origin: -1 unknown, 0 to 100 occupancy.
        data: Vec<i8>,
    }
);

message!(
    /// `nav_msgs/Path`.
    Path = "nav_msgs/msg/Path" {
        /// Stamp and frame.
        header: Header,
        /// The poses, in order.
        poses: Vec<PoseStamped>,
    }
);

message!(
    /// `vision_msgs/Point2D`: a point on an image, pixels.
    Point2D = "vision_msgs/msg/Point2D" {
        /// Column, pixels.
        x: f64,
        /// Row, pixels.
        y: f64,
    }
);

message!(
    /// `vision_msgs/Pose2D`: a point on an image and a rotation about it.
    VisionPose2D = "vision_msgs/msg/Pose2D" {
        /// The point, pixels.
        position: Point2D,
        /// Rotation, radians.
        theta: f64,
    }
);

message!(
    /// `vision_msgs/BoundingBox2D`: a box on an image, its centre and size in pixels.
    BoundingBox2D = "vision_msgs/msg/BoundingBox2D" {
        /// The box's centre (and rotation, which ssmg reads as 0).
        center: VisionPose2D,
        /// Width, pixels.
        size_x: f64,
        /// Height, pixels.
        size_y: f64,
    }
);

message!(
    /// `vision_msgs/ObjectHypothesis`: a class and its score.
    ObjectHypothesis = "vision_msgs/msg/ObjectHypothesis" {
        /// The class: a name, or an index into the detector's label list.
        class_id: String,
        /// The detector's confidence.
        score: f64,
    }
);

message!(
    /// `vision_msgs/ObjectHypothesisWithPose`.
    ObjectHypothesisWithPose = "vision_msgs/msg/ObjectHypothesisWithPose" {
        /// Class and score.
        hypothesis: ObjectHypothesis,
        /// A pose some detectors give (not read).
        pose: PoseWithCovariance,
    }
);

message!(
    /// `vision_msgs/Detection2D`: one object on an image.
    Detection2D = "vision_msgs/msg/Detection2D" {
        /// The image's stamp and frame.
        header: Header,
        /// Class hypotheses, best first by convention (ssmg takes the best score).
        results: Vec<ObjectHypothesisWithPose>,
        /// The box.
        bbox: BoundingBox2D,
        /// A tracking id (not read).
        id: String,
    }
);

message!(
    /// `vision_msgs/Detection2DArray`: a detector's output for one image, stamped
    /// with that image's stamp.
    Detection2DArray = "vision_msgs/msg/Detection2DArray" {
        /// The image's stamp and frame.
        header: Header,
        /// The objects.
        detections: Vec<Detection2D>,
    }
);

message!(
    /// `sensor_msgs/CompressedImage`.
    CompressedImage = "sensor_msgs/msg/CompressedImage" {
        /// Stamp and frame.
        header: Header,
        /// `png`, `jpeg`.
        format: String,
        /// The compressed bytes.
        data: Bytes,
    }
);

message!(
    /// `visualization_msgs/UVCoordinate`.
    UvCoordinate = "visualization_msgs/msg/UVCoordinate" {
        /// u.
        u: f32,
        /// v.
        v: f32,
    }
);

message!(
    /// `visualization_msgs/MeshFile`.
    MeshFile = "visualization_msgs/msg/MeshFile" {
        /// The file name.
        filename: String,
        /// Its bytes.
        data: Bytes,
    }
);

message!(
    /// `visualization_msgs/Marker` (Jazzy: with texture and mesh fields).
    Marker = "visualization_msgs/msg/Marker" {
        /// Stamp and frame.
        header: Header,
        /// Namespace.
        ns: String,
        /// Id within the namespace.
        id: i32,
        /// `type`: 0 arrow, 1 cube, 2 sphere, 3 cylinder, 4 line strip, 5 line list,
        /// 6 cube list, 7 sphere list, 8 points, 9 text.
        #[serde(rename = "type")]
        kind: i32,
        /// 0 add, 2 delete, 3 delete all.
        action: i32,
        /// Pose.
        pose: Pose,
        /// Size.
        scale: Vector3,
        /// Colour.
        color: ColorRgba,
        /// 0: forever.
        lifetime: Duration,
        /// Whether it moves with its frame.
        frame_locked: bool,
        /// Points of lists and strips.
        points: Vec<Point>,
        /// Per-point colours.
        colors: Vec<ColorRgba>,
        /// Texture URI.
        texture_resource: String,
        /// Texture.
        texture: CompressedImage,
        /// Texture coordinates.
        uv_coordinates: Vec<UvCoordinate>,
        /// Text of a text marker.
        text: String,
        /// Mesh URI.
        mesh_resource: String,
        /// Mesh.
        mesh_file: MeshFile,
        /// Whether to use the mesh's materials.
        mesh_use_embedded_materials: bool,
    }
);

message!(
    /// `visualization_msgs/MarkerArray`.
    MarkerArray = "visualization_msgs/msg/MarkerArray" {
        /// The markers.
        markers: Vec<Marker>,
    }
);

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn names_follow_ros_and_dds_conventions() {
        assert_eq!(Image::NAME, "sensor_msgs/msg/Image");
        assert_eq!(Image::dds_type_name(), "sensor_msgs::msg::dds_::Image_");
        assert_eq!(
            TfMessage::dds_type_name(),
            "tf2_msgs::msg::dds_::TFMessage_"
        );
    }

    #[test]
    fn a_string_is_length_text_and_nul_behind_the_header() {
        let b = encode(&StringMsg { data: "hi".into() }).unwrap();
        assert_eq!(b, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
        assert_eq!(decode::<StringMsg>(&b).unwrap().data, "hi");
    }

    #[test]
    fn other_encapsulations_and_short_buffers_are_refused() {
        assert!(decode::<StringMsg>(&[0, 1]).is_err());
        let e = decode::<StringMsg>(&[0, 0, 0, 0, 0, 0, 0, 3]).unwrap_err();
        assert!(e.to_string().contains("big-endian"), "{e}");
        let e = decode::<StringMsg>(&[0, 7, 0, 0, 1, 0, 0, 0, 0]).unwrap_err();
        assert!(e.to_string().contains("not plain CDR"), "{e}");
        // A length past the end.
        assert!(decode::<StringMsg>(&[0, 1, 0, 0, 200, 0, 0, 0, b'a']).is_err());
    }

    #[test]
    fn stamps_round_trip_through_seconds() {
        let t = Time::from_seconds(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert!((t.seconds() - 12.25).abs() < 1e-9);
        assert_eq!(Time::from_seconds(f64::NAN), Time::default());
    }

    proptest! {
        #[test]
        fn every_image_round_trips(w in 0u32..8, h in 0u32..8, enc in "[a-z0-9]{0,6}", seed in any::<u8>()) {
            let data: Vec<u8> = (0..(w * h * 3)).map(|i| (i as u8).wrapping_mul(seed)).collect();
            let m = Image {
                header: Header { stamp: Time { sec: 5, nanosec: 7 }, frame_id: "cam".into() },
                height: h, width: w, encoding: enc, is_bigendian: 0, step: w * 3, data: Bytes(data),
            };
            prop_assert_eq!(decode::<Image>(&encode(&m).unwrap()).unwrap(), m);
        }

        #[test]
        fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode::<Marker>(&bytes);
            let _ = decode::<CameraInfo>(&bytes);
            let _ = decode::<TfMessage>(&bytes);
        }
    }
}
