//! The ROS 2 messages a rosbag2 of the rig holds, as serde types, and their CDR encoding.
//!
//! **Encoding.** rosbag2 stores each message as its DDS payload: a 4-byte encapsulation header (`00 01 00 00`,
//! CDR little-endian; `00 00 00 00` big-endian) followed by the message in XCDR1 ("plain CDR"), every primitive
//! aligned to its size counted from the first byte *after* the header. The body is `cdr-encoding`'s (the CDR
//! serde implementation of RustDDS and ros2-client), which aligns relative to the start of the slice it is
//! given; this module adds and checks the header.
//!
//! **Definitions.** Each MCAP schema carries the message's definition in `ros2msg` encoding: the type's fields,
//! then every type it uses, each after a line of 80 `=` and `MSG: pkg/Type`, as `ros2 bag record` and the
//! Python `rosbags` package write them. The texts in `msg/` are the ROS 2 Humble definitions as rosbags
//! generates them (`typestore.generate_msgdef(name)`); `bench/bag_check.py` checks that they still agree.

use byteorder::{BigEndian, LittleEndian};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The stamp `ns` nanoseconds after the epoch (ROS time). Stamps before the epoch or past 2038 are not
    /// representable in ROS 2's `int32 sec` and are clamped.
    pub fn from_ns(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch; `None` for a negative stamp or `nanosec` ≥ 10⁹ (not a valid time).
    pub fn to_ns(self) -> Option<u64> {
        if self.sec < 0 || self.nanosec >= 1_000_000_000 {
            return None;
        }
        Some(self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec))
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/PointField`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

/// `PointField` datatypes.
pub mod datatype {
    pub const INT8: u8 = 1;
    pub const UINT8: u8 = 2;
    pub const INT16: u8 = 3;
    pub const UINT16: u8 = 4;
    pub const INT32: u8 = 5;
    pub const UINT32: u8 = 6;
    pub const FLOAT32: u8 = 7;
    pub const FLOAT64: u8 = 8;

    /// Bytes of one element of `datatype`; `None` for a datatype ROS does not define.
    pub fn size(datatype: u8) -> Option<usize> {
        match datatype {
            INT8 | UINT8 => Some(1),
            INT16 | UINT16 => Some(2),
            INT32 | UINT32 | FLOAT32 => Some(4),
            FLOAT64 => Some(8),
            _ => None,
        }
    }
}

/// `sensor_msgs/msg/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    pub is_dense: bool,
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

/// `geometry_msgs/msg/Vector3` (and `Point`: the same fields).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ColorRgba {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UvCoordinate {
    pub u: f32,
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` (ROS 2 Humble and later).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub r#type: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRgba,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Vector3>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UvCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

/// `Marker` types and actions.
pub mod marker {
    pub const LINE_STRIP: i32 = 4;
    pub const LINE_LIST: i32 = 5;
    pub const SPHERE_LIST: i32 = 7;
    pub const ADD: i32 = 0;
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

/// A message type of the bag: its ROS name and its `ros2msg` definition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgType {
    pub name: &'static str,
    pub definition: &'static str,
}

pub const POINT_CLOUD2: MsgType = MsgType {
    name: "sensor_msgs/msg/PointCloud2",
    definition: include_str!("msg/PointCloud2.msg"),
};
pub const IMAGE: MsgType = MsgType {
    name: "sensor_msgs/msg/Image",
    definition: include_str!("msg/Image.msg"),
};
pub const COMPRESSED_IMAGE: MsgType = MsgType {
    name: "sensor_msgs/msg/CompressedImage",
    definition: include_str!("msg/CompressedImage.msg"),
};
pub const CAMERA_INFO: MsgType = MsgType {
    name: "sensor_msgs/msg/CameraInfo",
    definition: include_str!("msg/CameraInfo.msg"),
};
pub const TF_MESSAGE: MsgType = MsgType {
    name: "tf2_msgs/msg/TFMessage",
    definition: include_str!("msg/TFMessage.msg"),
};
pub const MARKER_ARRAY: MsgType = MsgType {
    name: "visualization_msgs/msg/MarkerArray",
    definition: include_str!("msg/MarkerArray.msg"),
};

/// The MCAP schema encoding of [`MsgType::definition`] and the channels' message encoding.
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";

/// The encapsulation header of a little-endian plain-CDR payload.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("payload of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    Short(usize),
    #[error(
        "encapsulation header {0:02x?} is not plain CDR (00 01 little-endian or 00 00 big-endian); XCDR2 and \
         parameter lists are not read"
    )]
    Encapsulation([u8; 4]),
    #[error("not a valid CDR message of this type: {0}")]
    Body(String),
}

/// `value` as a rosbag2 payload: the little-endian header, then its XCDR1 body.
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    let mut out = CDR_LE_HEADER.to_vec();
    // Serialising into a Vec fails only on a sequence of unknown length, which serde's derive never produces.
    if let Err(e) = cdr_encoding::to_writer::<T, LittleEndian, _>(&mut out, value) {
        unreachable!("CDR serialisation into memory failed: {e}");
    }
    out
}

/// Decodes a rosbag2 payload (either byte order).
pub fn decode<T: DeserializeOwned>(payload: &[u8]) -> Result<T, CdrError> {
    let Some((head, body)) = payload.split_first_chunk::<4>() else {
        return Err(CdrError::Short(payload.len()));
    };
    // The options bytes (2, 3) carry the padding of the last element in XCDR2; plain CDR leaves them 0, but
    // writers differ, so only the representation identifier is checked.
    let result = match [head[0], head[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, BigEndian>(body),
        _ => return Err(CdrError::Encapsulation(*head)),
    };
    result
        .map(|(v, _)| v)
        .map_err(|e| CdrError::Body(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_alignment_counts_from_after_the_encapsulation_header() {
        // Time (8 bytes), then the string: length 2 ("a" + NUL), "a", NUL. A u32 after a 1-byte-long tail is
        // padded to the next multiple of 4 counted from the body's start, not the payload's.
        let h = Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "a".into(),
        };
        let bytes = encode(&h);
        assert_eq!(
            bytes,
            [0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 2, 0, 0, 0, b'a', 0]
        );
        assert_eq!(decode::<Header>(&bytes).unwrap(), h);
        // The header's body is 14 bytes (time 0..8, length 8..12, "a\0" 12..14): child_frame_id's length is
        // padded to body offset 16 (payload 20), and the first float64 to body offset 24 (payload 28), not to
        // a multiple of 8 of the payload.
        let v = TransformStamped {
            header: h,
            child_frame_id: String::new(),
            transform: Transform::default(),
        };
        let bytes = encode(&v);
        assert_eq!(&bytes[4 + 16..4 + 20], &[1, 0, 0, 0]);
        assert_eq!(bytes[4 + 20], 0);
        assert_eq!(bytes.len(), 4 + 24 + 7 * 8);
        assert_eq!(&bytes[4 + 24 + 6 * 8..], &1.0f64.to_le_bytes());
        assert_eq!(decode::<TransformStamped>(&bytes).unwrap(), v);
    }

    #[test]
    fn big_endian_payloads_decode_and_other_encapsulations_are_refused() {
        let be = [0u8, 0, 0, 0, 0, 0, 0, 7, 0, 0, 0, 9, 0, 0, 0, 1, 0];
        let t: Header = decode(&be).unwrap();
        assert_eq!(
            (t.stamp.sec, t.stamp.nanosec, t.frame_id.as_str()),
            (7, 9, "")
        );
        let e = decode::<Header>(&[0, 7, 0, 0, 1]).unwrap_err();
        assert!(matches!(e, CdrError::Encapsulation(_)), "{e}");
        assert!(matches!(decode::<Header>(&[0, 1]), Err(CdrError::Short(2))));
        // A string whose length runs past the end.
        let e = decode::<Header>(&[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 99, 0, 0, 0]).unwrap_err();
        assert!(matches!(e, CdrError::Body(_)), "{e}");
    }

    #[test]
    fn point_cloud_round_trips_with_its_byte_blob() {
        let pc = PointCloud2 {
            header: Header::default(),
            height: 1,
            width: 2,
            fields: vec![PointField {
                name: "x".into(),
                offset: 0,
                datatype: datatype::FLOAT32,
                count: 1,
            }],
            is_bigendian: false,
            point_step: 4,
            row_step: 8,
            data: [1.5f32.to_le_bytes(), 2.5f32.to_le_bytes()].concat(),
            is_dense: true,
        };
        let bytes = encode(&pc);
        assert_eq!(decode::<PointCloud2>(&bytes).unwrap(), pc);
        // The blob is a u32 length then the raw bytes, not 8 padded elements.
        let tail = &bytes[bytes.len() - 13..];
        assert_eq!(&tail[..4], &8u32.to_le_bytes());
        assert_eq!(tail[12], 1);
    }

    #[test]
    fn definitions_name_every_type_they_use() {
        for t in [
            POINT_CLOUD2,
            IMAGE,
            COMPRESSED_IMAGE,
            CAMERA_INFO,
            TF_MESSAGE,
            MARKER_ARRAY,
        ] {
            assert!(t.definition.contains("\nMSG: std_msgs/Header\n") || t.name.contains("TF"));
            let sep = "=".repeat(80);
            for part in t.definition.split(&sep).skip(1) {
                assert!(part.starts_with("\nMSG: "), "{}: {part}", t.name);
            }
        }
        assert!(TF_MESSAGE.definition.contains("MSG: std_msgs/Header"));
    }

    #[test]
    fn time_converts_both_ways() {
        let t = Time::from_ns(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec), (1_700_000_000, 123_456_789));
        assert_eq!(t.to_ns(), Some(1_700_000_000_123_456_789));
        assert_eq!(
            Time {
                sec: -1,
                nanosec: 0
            }
            .to_ns(),
            None
        );
        assert_eq!(
            Time {
                sec: 0,
                nanosec: 1_000_000_000
            }
            .to_ns(),
            None
        );
    }
}
