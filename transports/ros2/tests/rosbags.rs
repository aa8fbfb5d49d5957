//! priostack's ROS 2 type hashes and CDR against an implementation it did
//! not write: PyPI `rosbags` (its ROS 2 Jazzy message definitions, RIHS01
//! hasher and CDR serialiser), driven through `tests/rosbags_oracle.py` in
//! the examples' venv (`scripts/python-env.sh`). Plus the hashes published
//! for these types (docs/ROS2.md says where).

use priostack_ros2::msgs::{self, JointStateDecoder, Origin, RosMsg};
use priostack_ros2::typehash;
use priostack_wire::{self as wire, Message, MsgType};
use serde_json::{Value, json};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    let o = Command::new("bash")
        .arg(repo().join("scripts/python-env.sh"))
        .output()
        .expect("run scripts/python-env.sh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    PathBuf::from(String::from_utf8(o.stdout).unwrap().trim())
}

/// One request to the oracle.
fn rosbags(req: Value) -> Value {
    let mut child = Command::new(python())
        .arg(repo().join("transports/ros2/tests/rosbags_oracle.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the rosbags oracle");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(req.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "oracle: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn every_type_hash_equals_rosbags() {
    let names: Vec<&str> = typehash::ALL.iter().map(|t| t.name).collect();
    let theirs = rosbags(json!({ "hash": names }));
    for t in typehash::ALL {
        assert_eq!(t.rihs01(), theirs["hash"][t.name], "{}", t.name);
    }
}

#[test]
fn type_hashes_equal_the_published_ones() {
    // The published hashes (docs/ROS2.md, "Key expressions and type hashes").
    for (t, h) in [
        (
            &typehash::JOINT_STATE,
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        ),
        (
            &typehash::FLOAT64_MULTI_ARRAY,
            "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
        ),
        (
            &typehash::BOOL,
            "RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9",
        ),
        (
            &typehash::STRING_MSG,
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        ),
        (
            &typehash::POINT_CLOUD2,
            "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
        ),
        (
            &typehash::HEADER,
            "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
        ),
        (
            &typehash::TIME,
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
        ),
    ] {
        assert_eq!(t.rihs01(), h, "{}", t.name);
    }
}

fn header(sec: i64, nanosec: i64, frame: &str) -> Value {
    json!({"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame})
}

fn layout() -> Value {
    json!({"dim": [], "data_offset": 0})
}

#[test]
fn cdr_written_here_is_byte_identical_to_rosbags() {
    let mut ours = Vec::new();
    let mut buf = Vec::new();
    // Names of 2, 6 and 1 characters exercise the string padding; 3 values
    // after a u32 count the 8-byte alignment.
    msgs::encode_joint_state(
        &mut buf,
        7_000_000_009,
        &["j1", "joint2", "x"],
        &[1.0, -2.5, 3.25],
        &[0.1, 0.2, 0.3],
    );
    ours.push(hex(&buf));
    msgs::encode_command(&mut buf, &[0.5, -0.25, 1e-9]);
    ours.push(hex(&buf));
    msgs::encode_tactile(&mut buf, &[10000, 10150, 9999, 65535, 0]);
    ours.push(hex(&buf));
    msgs::encode_bytes(&mut buf, b"xyz");
    ours.push(hex(&buf));
    msgs::encode_tof(
        &mut buf,
        5_000_000_001,
        2,
        3,
        &[100, 200, 300, 400, 500, 4000],
        &[5, 9, 0, 5, 255, 5],
    );
    ours.push(hex(&buf));
    msgs::encode_bool(&mut buf, true);
    ours.push(hex(&buf));
    msgs::encode_string(&mut buf, "{\"schema\":\"priostack.monitor/1\"}");
    ours.push(hex(&buf));
    let mut points = Vec::new();
    for (d, s) in [
        (100u16, 5u8),
        (200, 9),
        (300, 0),
        (400, 5),
        (500, 255),
        (4000, 5),
    ] {
        points.extend_from_slice(&d.to_le_bytes());
        points.extend_from_slice(&[s, 0]);
    }
    let field = |name: &str, offset: u32, datatype: u8| json!({"name": name, "offset": offset, "datatype": datatype, "count": 1});
    let theirs = rosbags(json!({"serialize": [
        ["sensor_msgs/msg/JointState", {"header": header(7, 9, ""), "name": ["j1", "joint2", "x"],
            "position": [1.0, -2.5, 3.25], "velocity": [0.1, 0.2, 0.3], "effort": []}],
        ["std_msgs/msg/Float64MultiArray", {"layout": layout(), "data": [0.5, -0.25, 1e-9]}],
        ["std_msgs/msg/UInt16MultiArray", {"layout": layout(), "data": [10000, 10150, 9999, 65535, 0]}],
        ["std_msgs/msg/UInt8MultiArray", {"layout": layout(), "data": [120, 121, 122]}],
        ["sensor_msgs/msg/PointCloud2", {"header": header(5, 1, ""), "height": 2, "width": 3,
            "fields": [field("distance", 0, 4), field("status", 2, 2)], "is_bigendian": false,
            "point_step": 4, "row_step": 12, "data": points, "is_dense": true}],
        ["std_msgs/msg/Bool", {"data": true}],
        ["std_msgs/msg/String", {"data": "{\"schema\":\"priostack.monitor/1\"}"}],
    ]}));
    let theirs: Vec<&str> = theirs["serialize"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
        assert_eq!(a, b, "message {i}");
    }
    assert_eq!(ours.len(), theirs.len());
}

fn origin() -> Origin {
    Origin {
        publisher: 3,
        sequence: 11,
        source_ns: 12_000_000_000,
        stamps: msgs::Stamps::Header,
    }
}

#[test]
fn cdr_written_by_rosbags_decodes_here() {
    let field = |name: &str, offset: u32, datatype: u8, count: u32| json!({"name": name, "offset": offset, "datatype": datatype, "count": count});
    // A broadcaster's order with the gripper first; a stranger's point
    // cloud with x, y, z (FLOAT32) before the ToF fields and 16-byte points.
    let mut cloud = Vec::new();
    for k in 0u16..4 {
        cloud.extend_from_slice(&[0u8; 12]);
        cloud.extend_from_slice(&(1000 + k).to_le_bytes());
        cloud.extend_from_slice(&[if k % 2 == 0 { 5 } else { 255 }, 0]);
    }
    let theirs = rosbags(json!({"serialize": [
        ["sensor_msgs/msg/JointState", {"header": header(12, 500, "base"),
            "name": ["finger", "j3", "j1", "j2"], "position": [0.04, 3.0, 1.0, 2.0],
            "velocity": [0.0, 0.3, 0.1, 0.2], "effort": [1.0, 2.0, 3.0, 4.0]}],
        ["sensor_msgs/msg/PointCloud2", {"header": header(12, 2, "ring"), "height": 1, "width": 4,
            "fields": [field("x", 0, 7, 1), field("y", 4, 7, 1), field("z", 8, 7, 1),
                       field("distance", 12, 4, 1), field("status", 14, 2, 1)],
            "is_bigendian": false, "point_step": 16, "row_step": 64, "data": cloud, "is_dense": true}],
        ["std_msgs/msg/Float64MultiArray", {"layout": {"dim": [{"label": "joints", "size": 2, "stride": 2}],
            "data_offset": 0}, "data": [0.25, -0.5]}],
    ]}));
    let bytes: Vec<Vec<u8>> = theirs["serialize"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| unhex(v.as_str().unwrap()))
        .collect();
    let chain: Vec<String> = ["j1", "j2", "j3"].map(String::from).to_vec();
    let mut d = JointStateDecoder::new(&chain);
    let mut out = vec![0u8; 4096];
    let n = d.decode(&bytes[0], origin(), &mut out).unwrap();
    let (h, m) = wire::decode(&out[..n], MsgType::JointState).unwrap();
    assert_eq!(
        (h.publisher, h.sequence, h.stamp_ns),
        (3, 11, 12_000_000_500)
    );
    assert_eq!(
        m,
        Message::JointState {
            q: &[1.0, 2.0, 3.0],
            qdot: &[0.1, 0.2, 0.3]
        }
    );

    let n = msgs::decode_sensor(RosMsg::PointCloud2, &bytes[1], origin(), &mut out).unwrap();
    let (h, m) = wire::decode(&out[..n], MsgType::Tof).unwrap();
    assert_eq!(h.stamp_ns, 12_000_000_002);
    assert_eq!(
        m,
        Message::Tof {
            sensors: 1,
            zones: 4,
            distance_mm: &[1000, 1001, 1002, 1003],
            status: &[5, 255, 5, 255]
        }
    );
    let v: Vec<f64> = msgs::decode_command(&bytes[2]).unwrap().iter().collect();
    assert_eq!(v, [0.25, -0.5]);
}

#[test]
fn cdr_written_here_decodes_in_rosbags() {
    let mut js = Vec::new();
    msgs::encode_joint_state(
        &mut js,
        3_000_000_004,
        &["a", "bb"],
        &[0.5, 1.5],
        &[-1.0, 1.0],
    );
    let mut cmd = Vec::new();
    msgs::encode_command(&mut cmd, &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]);
    let mut tof = Vec::new();
    msgs::encode_tof(&mut tof, 8, 1, 2, &[7, 8], &[5, 9]);
    let r = rosbags(json!({"deserialize": [
        ["sensor_msgs/msg/JointState", hex(&js)],
        ["std_msgs/msg/Float64MultiArray", hex(&cmd)],
        ["sensor_msgs/msg/PointCloud2", hex(&tof)],
    ]}));
    let d = &r["deserialize"];
    assert_eq!(d[0]["header"]["stamp"], json!({"sec": 3, "nanosec": 4}));
    assert_eq!(d[0]["name"], json!(["a", "bb"]));
    assert_eq!(d[0]["position"], json!([0.5, 1.5]));
    assert_eq!(d[0]["velocity"], json!([-1.0, 1.0]));
    assert_eq!(d[1]["data"], json!([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]));
    assert_eq!(d[2]["width"], 2);
    assert_eq!(d[2]["fields"][0]["name"], "distance");
    assert_eq!(d[2]["data"], json!([7, 0, 5, 0, 8, 0, 9, 0]));
}
