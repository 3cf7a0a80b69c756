//! Integration tests of `ssmg-ros2` against independent implementations: rosbags (a
//! pure-Python rosbag reader and writer with its own CDR serialiser) for the wire
//! format and for bags, Foxglove's mcap-ros2-support as a second bag reader, and
//! Eclipse Cyclone DDS (its Python binding) for live topics.
//!
//! The Python peers run from the interpreter in `SSMG_PYTHON`, else
//! `target/py-venv/bin/python` (which `scripts/test` creates and fills); a missing peer
//! fails the test with one line, it never passes silently.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use serde_json::{Value, json};
use ssmg_ros2::msg::{self, *};

fn workspace() -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python with the peers installed, or a one-line failure.
fn python() -> PathBuf {
    let p = std::env::var_os("SSMG_PYTHON").map_or_else(
        || workspace().join("target/py-venv/bin/python"),
        PathBuf::from,
    );
    let ok = Command::new(&p)
        .args(["-c", "import rosbags, mcap_ros2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "peer missing: {} cannot import rosbags and mcap_ros2 (run scripts/test, or set SSMG_PYTHON)",
        p.display()
    );
    p
}

/// Runs a peer script with JSON on stdin, returns its JSON.
fn peer(script: &str, input: &Value) -> Value {
    let mut child = Command::new(python())
        .arg(workspace().join("ssmg-ros2/tests/peer").join(script))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn hex(b: &[u8]) -> String {
    use std::fmt::Write as _;
    b.iter().fold(String::new(), |mut s, x| {
        let _ = write!(s, "{x:02x}");
        s
    })
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_734_000_123,
            nanosec: 456_789_000,
        },
        frame_id: frame.into(),
    }
}

fn pose() -> Pose {
    Pose {
        position: Point {
            x: 1.25,
            y: -3.5,
            z: 0.125,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.382_683_432_365_089_8,
            w: 0.923_879_532_511_286_7,
        },
    }
}

fn covariance() -> Covariance {
    let mut c = [0.0; 36];
    for (i, v) in c.iter_mut().enumerate() {
        *v = i as f64 * 0.01;
    }
    Covariance(c)
}

fn transform(parent: &str, child: &str) -> TransformStamped {
    TransformStamped {
        header: header(parent),
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 {
                x: 0.1,
                y: 0.0,
                z: 1.31,
            },
            rotation: Quaternion {
                x: -0.5,
                y: 0.5,
                z: -0.5,
                w: 0.5,
            },
        },
    }
}

fn marker(id: i32) -> Marker {
    Marker {
        header: header("map"),
        ns: "ssmg/nodes".into(),
        id,
        kind: 9,
        action: 0,
        pose: pose(),
        scale: Vector3 {
            x: 0.2,
            y: 0.2,
            z: 0.2,
        },
        color: ColorRgba {
            r: 1.0,
            g: 0.5,
            b: 0.25,
            a: 1.0,
        },
        lifetime: Duration { sec: 0, nanosec: 5 },
        frame_locked: true,
        points: vec![pose().position, Point::default()],
        colors: vec![ColorRgba {
            r: 0.0,
            g: 1.0,
            b: 0.0,
            a: 0.5,
        }],
        texture_resource: String::new(),
        texture: CompressedImage {
            header: header(""),
            format: "png".into(),
            data: Bytes(vec![1, 2, 3]),
        },
        uv_coordinates: vec![UvCoordinate { u: 0.5, v: 0.25 }],
        text: "junction 7: chair (2)".into(),
        mesh_resource: String::new(),
        mesh_file: MeshFile {
            filename: "m.stl".into(),
            data: Bytes(vec![9]),
        },
        mesh_use_embedded_materials: false,
    }
}

/// One sample of every message type, as (ROS name, bytes, JSON of the value, a
/// decoder that re-encodes what it read).
type Sample = (&'static str, Vec<u8>, Value, fn(&[u8]) -> (Vec<u8>, Value));

fn sample<M: RosMessage + serde::Serialize>(m: &M) -> Sample {
    fn back<M: RosMessage + serde::Serialize>(b: &[u8]) -> (Vec<u8>, Value) {
        let m: M = msg::decode(b).unwrap();
        (msg::encode(&m).unwrap(), serde_json::to_value(&m).unwrap())
    }
    (
        M::NAME,
        msg::encode(m).unwrap(),
        serde_json::to_value(m).unwrap(),
        back::<M>,
    )
}

// One literal per message type: long, and clearer in one place than split up.
#[allow(clippy::too_many_lines)]
fn samples() -> Vec<Sample> {
    let image = Image {
        header: header("camera_color_optical_frame"),
        height: 2,
        width: 3,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 9,
        data: Bytes((0..18).collect()),
    };
    let info = CameraInfo {
        header: header("camera_color_optical_frame"),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, -0.2, 0.0, 0.0, 0.05],
        k: [380.5, 0.0, 320.0, 0.0, 380.5, 240.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            380.5, 0.0, 320.0, 0.0, 0.0, 380.5, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest {
            x_offset: 1,
            y_offset: 2,
            height: 3,
            width: 4,
            do_rectify: true,
        },
    };
    let odom = Odometry {
        header: header("odom"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: pose(),
            covariance: covariance(),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: 0.25,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: -0.5,
                },
            },
            covariance: covariance(),
        },
    };
    let grid = OccupancyGrid {
        header: header("map"),
        info: MapMetaData {
            map_load_time: Time { sec: 3, nanosec: 4 },
            resolution: 0.05,
            width: 3,
            height: 2,
            origin: pose(),
        },
        data: vec![-1, 0, 100, 50, -1, 0],
    };
    let path = msg::Path {
        header: header("map"),
        poses: vec![
            PoseStamped {
                header: header("map"),
                pose: pose(),
            },
            PoseStamped::default(),
        ],
    };
    vec![
        sample(&StringMsg {
            data: "{\"stage\": \"exploring\"}".into(),
        }),
        sample(&header("odom")),
        sample(&image),
        sample(&Image {
            encoding: "32FC1".into(),
            height: 1,
            width: 1,
            step: 4,
            data: Bytes(1.5f32.to_le_bytes().to_vec()),
            ..image.clone()
        }),
        sample(&info),
        sample(&odom),
        sample(&grid),
        sample(&path),
        sample(&Twist {
            linear: Vector3 {
                x: 0.3,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.7,
            },
        }),
        sample(&PoseStamped {
            header: header("map"),
            pose: pose(),
        }),
        sample(&transform("base_link", "camera_link")),
        sample(&TfMessage {
            transforms: vec![transform("odom", "base_link"), transform("a", "b")],
        }),
        sample(&marker(7)),
        sample(&MarkerArray {
            markers: vec![marker(1), marker(2)],
        }),
        sample(&TfMessage { transforms: vec![] }),
        sample(&detections()),
    ]
}

/// A detector's output: two objects, one with two hypotheses, one with none.
fn detections() -> Detection2DArray {
    let object = |class: &str, score: f64| ObjectHypothesisWithPose {
        hypothesis: ObjectHypothesis {
            class_id: class.into(),
            score,
        },
        pose: PoseWithCovariance {
            pose: pose(),
            covariance: covariance(),
        },
    };
    Detection2DArray {
        header: header("camera_color_optical_frame"),
        detections: vec![
            Detection2D {
                header: header("camera_color_optical_frame"),
                results: vec![object("chair", 0.875), object("56", 0.25)],
                bbox: BoundingBox2D {
                    center: VisionPose2D {
                        position: Point2D {
                            x: 320.5,
                            y: 240.25,
                        },
                        theta: 0.125,
                    },
                    size_x: 64.0,
                    size_y: 48.5,
                },
                id: "track-7".into(),
            },
            Detection2D {
                header: header(""),
                results: vec![],
                bbox: BoundingBox2D::default(),
                id: String::new(),
            },
        ],
    }
}

#[test]
fn every_message_is_byte_for_byte_what_rosbags_writes_and_reads_both_ways() {
    let samples = samples();
    let input: Vec<Value> = samples
        .iter()
        .map(|(name, bytes, _, _)| json!({"type": name, "hex": hex(bytes)}))
        .collect();
    let answers = peer("cdr_peer.py", &Value::Array(input));
    let answers = answers.as_array().unwrap();
    assert_eq!(answers.len(), samples.len());
    for ((name, ours, value, back), theirs) in samples.iter().zip(answers) {
        // rosbags read our bytes as our values ...
        assert_eq!(
            &theirs["decoded"], value,
            "{name}: rosbags read other values"
        );
        // ... and writes those values as our bytes ...
        let theirs_bytes = unhex(theirs["hex"].as_str().unwrap());
        assert_eq!(&theirs_bytes, ours, "{name}: bytes differ");
        // ... which we read back as the same values.
        let (again, decoded) = back(&theirs_bytes);
        assert_eq!(
            &decoded, value,
            "{name}: we read rosbags' bytes as other values"
        );
        assert_eq!(&again, ours, "{name}");
    }
}

// ---------------------------------------------------------------------------------
// Bags written by rosbags, replayed by ssmg.

use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{DepthFrame, GridSpec};
use ssmg_policy::{Action, Command as NavCommand, Driver};
use ssmg_ros2::replay::{ReplayConfig, ReplayStats, Topics, replay};

/// A fresh folder under the temporary directory.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssmg-ros2-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A short drive through a generated house: the frames as files, and the memory the
/// same frames build in process.
struct Drive {
    dir: PathBuf,
    manifest: Value,
    frames: Vec<DepthFrame>,
}

fn drive(name: &str, steps: usize) -> Drive {
    use ssmg_sim::sim::{BaseNoise, Camera, SimBase};
    use std::sync::Arc;
    let world =
        Arc::new(ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 4).unwrap());
    let camera = Camera::new(160, 120).unwrap();
    let main = world.main_component();
    let start = (0..main.spec().len()).find(|&i| main.data()[i]).unwrap();
    let p = main.spec().cell_center(main.spec().cell_at(start));
    let mut base = SimBase::new(
        world,
        camera,
        ssmg_policy::Pose2::new(p.x, p.y, 0.0),
        BaseNoise::default(),
        1,
    );
    let dir = scratch(name);
    let mut entries = Vec::new();
    let mut frames = Vec::new();
    for i in 0..steps {
        let obs = base.observe().unwrap();
        let pose = obs.base_in_world;
        let o = &obs.observation;
        let rgb = dir.join(format!("{i}.rgb"));
        let depth = dir.join(format!("{i}.depth"));
        std::fs::write(&rgb, o.rgb.data()).unwrap();
        let bytes: Vec<u8> = o
            .frame
            .depth()
            .data()
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        std::fs::write(&depth, bytes).unwrap();
        let stamp_ns = 1_700_000_000_000_000_000i64 + i as i64 * 66_666_667;
        entries.push(json!({"stamp_ns": stamp_ns, "rgb": rgb, "depth": depth,
                            "base": [pose.x_m, pose.y_m, pose.yaw_rad]}));
        frames.push(o.frame.clone());
        let action = if i % 4 == 3 {
            Action::Forward
        } else {
            Action::TurnLeft
        };
        base.act(&NavCommand::Discrete(action)).unwrap();
    }
    let k = camera.intrinsics;
    let manifest = json!({
        "out": dir.join("bag"),
        "frames": entries,
        "camera": {"width": k.width(), "height": k.height(), "fx": k.fx(), "fy": k.fy(),
                   "cx": k.cx(), "cy": k.cy(), "height_m": camera.height_m},
    });
    Drive {
        dir,
        manifest,
        frames,
    }
}

/// The memory `frames` build in process, on the replay's lattice.
fn in_process(frames: &[ssmg_map::DepthFrame]) -> Memory {
    let mut m = Memory::new(spec(), MemoryConfig::default()).unwrap();
    for f in frames {
        m.occupancy_mut().integrate(f).unwrap();
    }
    m
}

/// Free cells of a memory's map.
fn free(m: &Memory) -> u64 {
    ssmg_ros2::replay::MemoryFigures::of(m).free_cells
}

fn spec() -> GridSpec {
    GridSpec::new(0.05, [-5.0, -5.0], 600, 600).unwrap()
}

fn write_bag(manifest: &Value) -> PathBuf {
    peer("write_bag.py", manifest);
    PathBuf::from(manifest["out"].as_str().unwrap())
}

fn replayed(
    bag: &std::path::Path,
    topics: &Topics,
) -> Result<(Memory, ReplayStats), ssmg_ros2::Ros2Error> {
    let config = ReplayConfig {
        topics: topics.clone(),
        ..ReplayConfig::default()
    };
    // The replay's grid lies on the fixed frame's lattice, as spec()'s does: the same
    // frames mark the same cells.
    replay(bag, &config, 30.0, MemoryConfig::default(), |_| {}).map(|r| (r.memory, r.stats))
}

#[test]
fn a_bag_that_rosbags_wrote_builds_the_memory_the_same_frames_build_in_process() {
    let d = drive("same", 24);
    let bag = write_bag(&d.manifest);
    let (memory, stats) = replayed(&bag, &Topics::default()).unwrap();
    let mut reference = Memory::new(spec(), MemoryConfig::default()).unwrap();
    for f in &d.frames {
        reference.occupancy_mut().integrate(f).unwrap();
    }
    reference.refresh();
    assert_eq!(stats.frames, 24, "{stats:?}");
    assert_eq!((stats.skipped, stats.undecodable), (0, 0), "{stats:?}");
    let nodes = reference
        .skeleton()
        .map_or(0, ssmg_skeleton::SkeletonGraph::node_count) as u64;
    assert!(nodes > 0, "the drive mapped nothing worth a skeleton");
    assert_eq!(stats.memory.skeleton_nodes, nodes);
    assert_eq!(stats.memory.objects, reference.objects().len() as u64);
    assert_eq!(stats.memory.free_cells, free(&reference));
    assert_eq!(free(&memory), free(&reference));
    // The one-file form of the bag reads the same.
    let mcap = bag_file(&bag);
    let (_, again) = replayed(&mcap, &Topics::default()).unwrap();
    assert_eq!(again.frames, stats.frames);
    let _ = std::fs::remove_dir_all(&d.dir);
}

fn bag_file(bag: &std::path::Path) -> PathBuf {
    ssmg_ros2::replay::bag_files(bag).unwrap().remove(0)
}

#[test]
fn odometry_and_a_static_camera_transform_pose_frames_as_tf_does() {
    let d = drive("odometry", 16);
    let mut manifest = d.manifest.clone();
    manifest["odometry"] = json!(true);
    let bag = write_bag(&manifest);
    // Without the odometry topic there is no chain to the base: every frame skipped.
    let (_, none) = replayed(&bag, &Topics::default()).unwrap();
    assert_eq!((none.frames, none.skipped), (0, 16), "{none:?}");
    let topics = Topics {
        odometry: "/odom".into(),
        ..Topics::default()
    };
    let (memory, stats) = replayed(&bag, &topics).unwrap();
    assert_eq!((stats.frames, stats.skipped), (16, 0), "{stats:?}");
    assert_eq!(free(&memory), free(&in_process(&d.frames)));
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn a_camera_mount_in_the_config_poses_frames_as_tf_static_does() {
    // A robot without a URDF publisher, or a bag recorded without /tf_static: the
    // mount given as `topics.static_transforms` instead.
    let d = drive("static", 12);
    let bag = write_bag(&d.manifest);
    let (_, with_tf) = replayed(&bag, &Topics::default()).unwrap();
    assert_eq!(with_tf.frames, 12, "{with_tf:?}");
    // The bag's /tf_static unread: no chain from the base to the camera.
    let unread = Topics {
        tf_static: "/not_recorded".into(),
        ..Topics::default()
    };
    let (_, none) = replayed(&bag, &unread).unwrap();
    assert_eq!((none.frames, none.skipped), (0, 12), "{none:?}");
    let height_m = d.manifest["camera"]["height_m"].as_f64().unwrap();
    let mounted = Topics {
        static_transforms: vec![ssmg_ros2::replay::StaticTransform {
            parent: "base_link".into(),
            child: "camera_color_optical_frame".into(),
            translation_m: [0.0, 0.0, height_m],
            rotation_xyzw: [-0.5, 0.5, -0.5, 0.5],
        }],
        ..unread
    };
    mounted.validate().unwrap();
    let (memory, stats) = replayed(&bag, &mounted).unwrap();
    assert_eq!((stats.frames, stats.skipped), (12, 0), "{stats:?}");
    assert_eq!(free(&memory), free(&in_process(&d.frames)));
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn millimetre_depth_replays_too() {
    let mut d = drive("mm", 8);
    d.manifest["depth_encoding"] = json!("16UC1");
    let bag = write_bag(&d.manifest);
    let (_, stats) = replayed(&bag, &Topics::default()).unwrap();
    assert_eq!((stats.frames, stats.skipped), (8, 0), "{stats:?}");
    assert!(stats.memory.free_cells > 1000, "{stats:?}");
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn regression_bad_bags_are_one_line_errors_or_counted_skips_never_panics() {
    let mut d = drive("bad", 6);
    d.manifest["extra_topic"] = json!({"topic": "/chatter", "type": "std_msgs/msg/String"});
    let bag = write_bag(&d.manifest);
    // A configured topic the bag lacks.
    let topics = Topics {
        depth: "/camera/aligned_depth/image_raw".into(),
        ..Topics::default()
    };
    let e = replayed(&bag, &topics).unwrap_err().to_string();
    assert!(
        e.contains("no messages on /camera/aligned_depth/image_raw"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1);
    // A topic of another schema.
    let topics = Topics {
        color: "/chatter".into(),
        ..Topics::default()
    };
    let e = replayed(&bag, &topics).unwrap_err().to_string();
    assert!(
        e.contains("/chatter: has schema \"std_msgs/msg/String\""),
        "{e}"
    );
    // No transform chain to the fixed frame: every frame is skipped and counted.
    let topics = Topics {
        fixed_frame: "map".into(),
        ..Topics::default()
    };
    let (_, stats) = replayed(&bag, &topics).unwrap();
    assert_eq!((stats.frames, stats.skipped), (0, 6), "{stats:?}");
    // A truncated file.
    let mcap = bag_file(&bag);
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = d.dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    // A cut file gives what came before the cut; rosbags writes one chunk of all
    // the messages, so here that is nothing, and the error says where the file ends.
    let e = replayed(&cut, &Topics::default()).unwrap_err().to_string();
    assert!(e.contains("claims") && e.contains("are left"), "{e}");
    assert_eq!(e.lines().count(), 1);
    // Not a bag at all.
    let e = replayed(&d.dir.join("0.rgb"), &Topics::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not an MCAP file"), "{e}");
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn the_published_memory_is_what_rosbags_reads_and_matches_the_memory() {
    use ssmg_ros2::publish::{graph_markers, occupancy_msg, path_msg};
    let d = drive("publish", 16);
    let mut memory = Memory::new(spec(), MemoryConfig::default()).unwrap();
    for f in &d.frames {
        memory.occupancy_mut().integrate(f).unwrap();
    }
    memory.refresh();
    let stamp = Time { sec: 9, nanosec: 1 };
    let grid = occupancy_msg(&memory, "odom", &stamp);
    let markers = graph_markers(&memory, "odom", &stamp);
    let path = path_msg(
        &[
            nalgebra::Point2::new(0.5, 1.5),
            nalgebra::Point2::new(2.0, 1.0),
        ],
        "odom",
        &stamp,
    );
    let samples = [sample(&grid), sample(&markers), sample(&path)];
    let input: Vec<Value> = samples
        .iter()
        .map(|(name, bytes, _, _)| json!({"type": name, "hex": hex(bytes)}))
        .collect();
    let answers = peer("cdr_peer.py", &Value::Array(input));
    for ((name, ours, value, _), theirs) in samples.iter().zip(answers.as_array().unwrap()) {
        assert_eq!(&theirs["decoded"], value, "{name}");
        assert_eq!(&unhex(theirs["hex"].as_str().unwrap()), ours, "{name}");
    }
    // The grid says what the memory says (cut to the known cells: the unit test has
    // it cell for cell).
    let states = memory.occupancy().state_grid();
    assert!(grid.data.len() < states.data().len());
    let occupied = states
        .data()
        .iter()
        .filter(|&&s| s == ssmg_map::CellState::Occupied)
        .count();
    assert_eq!(grid.data.iter().filter(|&&v| v == 100).count(), occupied);
    let free = states
        .data()
        .iter()
        .filter(|&&s| s == ssmg_map::CellState::Free)
        .count();
    assert!(free > 100);
    assert_eq!(grid.data.iter().filter(|&&v| v == 0).count(), free);
    // One sphere per junction and endpoint of the graph.
    let spheres: usize = markers
        .markers
        .iter()
        .filter(|m| m.kind == 7)
        .map(|m| m.points.len())
        .sum();
    assert_eq!(spheres, memory.graph().nodes().count());
    assert!(spheres > 0);
    let _ = std::fs::remove_dir_all(&d.dir);
}

/// Runs the test `name` of this binary again, alone, inside a private network
/// namespace with only loopback up (DDS discovery multicasts on every interface; here
/// nothing leaves the machine). Returns `false` in that inner run, which does the work.
fn rerun_in_private_network(name: &str) -> bool {
    if std::env::var_os("SSMG_NETNS_INNER").is_some() {
        return false;
    }
    let exe = std::env::current_exe().unwrap();
    let out = Command::new("unshare")
        .args([
            "-n",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$0\" \"$@\"",
        ])
        .arg(&exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env("SSMG_NETNS_INNER", "1")
        .output();
    let out = match out {
        Ok(o) => o,
        Err(e) => panic!("cannot make a private network namespace (unshare -n, as root): {e}"),
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("unshare failed") && !stderr.contains("Operation not permitted"),
        "cannot make a private network namespace (unshare -n needs root): {stderr}"
    );
    assert!(
        out.status.success(),
        "{name} failed in its network namespace:\n{}\n{stderr}",
        String::from_utf8_lossy(&out.stdout)
    );
    true
}

/// What a node thread returns: its figures, its memory, its events as text.
type NodeRun = (ssmg_ros2::node::NodeStats, Memory, Vec<String>);

/// A live node on its own thread until the flag returned is set.
fn spawn_node(
    config: ssmg_ros2::node::NodeConfig,
) -> (
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    std::thread::JoinHandle<NodeRun>,
) {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let handle = std::thread::spawn({
        let stop = stop.clone();
        move || {
            let mut node =
                ssmg_ros2::node::RosNode::new(config, spec(), MemoryConfig::default()).unwrap();
            let mut events = Vec::new();
            let stats = node
                .run(None, &stop, |e| events.push(e.to_string()))
                .unwrap();
            (stats, node.memory().clone(), events)
        }
    });
    (stop, handle)
}

#[test]
fn a_live_node_maps_what_a_cyclone_dds_robot_publishes() {
    use ssmg_ros2::node::NodeConfig;
    use std::sync::atomic::Ordering;
    if rerun_in_private_network("a_live_node_maps_what_a_cyclone_dds_robot_publishes") {
        return;
    }
    let python = python();
    let ok = Command::new(&python)
        .args(["-c", "import cyclonedds"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "peer missing: {} cannot import cyclonedds (run scripts/test)",
        python.display()
    );
    let frames = 30;
    let d = drive("live", frames);
    let config = NodeConfig {
        publish_period_s: 0.25,
        stale_after_s: 2.0,
        ..NodeConfig::default()
    };
    let (stop, node) = spawn_node(config);
    let mut manifest = d.manifest.clone();
    manifest["hz"] = json!(15.0);
    manifest["listen_s"] = json!(2.0);
    let got = peer("dds_peer.py", &manifest);
    stop.store(true, Ordering::Relaxed);
    let (stats, memory, events) = node.join().unwrap();
    eprintln!("peer: {got}\nnode: {stats:?}\nevents: {events:?}");
    let mut reference = Memory::new(spec(), MemoryConfig::default()).unwrap();
    for f in &d.frames {
        reference.occupancy_mut().integrate(f).unwrap();
    }
    reference.refresh();
    // Every frame sent at 15 Hz was integrated: none dropped, none skipped.
    assert_eq!(got["sent"], json!(frames), "{got}");
    assert_eq!(stats.frames, frames as u64, "{stats:?} {events:?} {got}");
    assert_eq!((stats.skipped, stats.undecodable), (0, 0), "{events:?}");
    assert_eq!(free(&memory), free(&reference));
    assert_eq!(stats.memory.free_cells, free(&reference));
    // What the peer received is the map of those frames, in the fixed frame (on a
    // grid of the node's own size around the first frame, on the frame's lattice).
    let map = &got["map"];
    let grid = ssmg_ros2::publish::occupancy_msg(&memory, "odom", &Time::default());
    assert_eq!(map["frame_id"], json!("odom"), "{got}");
    assert_eq!(map["width"], json!(grid.info.width), "{got}");
    assert_eq!(map["height"], json!(grid.info.height), "{got}");
    assert_eq!(map["free"], json!(free(&reference)), "{got}");
    // No goal: the robot was held still.
    assert!(got["twists"].as_u64().unwrap() > 0, "{got}");
    assert_eq!(got["nonzero_twists"], json!(0), "{got}");
    assert!(stats.commands > 0);
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn regression_bad_live_messages_are_events_and_the_node_keeps_mapping() {
    use ssmg_ros2::node::NodeConfig;
    use std::sync::atomic::Ordering;
    if rerun_in_private_network(
        "regression_bad_live_messages_are_events_and_the_node_keeps_mapping",
    ) {
        return;
    }
    let d = drive("live-bad", 7);
    let config = NodeConfig {
        publish_period_s: 0.25,
        stale_after_s: 0.5,
        ..NodeConfig::default()
    };
    let (stop, node) = spawn_node(config);
    let mut manifest = d.manifest.clone();
    manifest["hz"] = json!(15.0);
    manifest["listen_s"] = json!(0.0);
    manifest["bad"] = json!(true);
    peer("dds_peer.py", &manifest);
    // Let the last good frames be paired and the last bad one run out of patience.
    std::thread::sleep(std::time::Duration::from_millis(800));
    stop.store(true, Ordering::Relaxed);
    let (stats, _, events) = node.join().unwrap();
    eprintln!("node: {stats:?}\nevents: {events:#?}");
    let has = |needle: &str| events.iter().any(|e| e.contains(needle));
    // The NaN-and-zero frame and the two frames sent out of order are integrated.
    assert_eq!(stats.frames, 3, "{stats:?} {events:#?}");
    // The frame whose colour partner was unreadable, the half-size depth image and the
    // frame in a TF loop are skipped, each with its reason.
    assert_eq!(stats.skipped, 3, "{stats:?} {events:#?}");
    assert!(
        has("/camera/color/image_raw: the message at 1700000000.000 s refused: colour encoding"),
        "{events:#?}"
    );
    assert!(has("no colour image near its stamp"), "{events:#?}");
    assert!(has("bytes of data, expected step"), "{events:#?}");
    assert!(has("no transform odom <- loop_a"), "{events:#?}");
    // The Image cut after its header is counted and named.
    assert_eq!(stats.undecodable, 1, "{stats:?}");
    assert!(has("/camera/depth/image_raw: cannot decode"), "{events:#?}");
    let _ = std::fs::remove_dir_all(&d.dir);
}

/// What [`over_dds`] returns: each subtask's end, steps and where the base stopped;
/// the base's trajectory; the node's figures.
type OverDds = (
    Vec<(ssmg_policy::SubtaskEnd, u32, nalgebra::Point2<f64>)>,
    Vec<ssmg_policy::Pose2>,
    ssmg_ros2::node::NodeStats,
    Vec<ssmg_policy::SubtaskResult>,
);

/// A box detector on the robot's side of DDS and the navigator's reader of its topic.
struct OverDdsDetections {
    robot: Box<dyn ssmg_map::Detector + Send>,
    navigator: ssmg_ros2::detections::TopicDetector,
}

/// Runs `ep` with `nav` stepping on `base` through DDS: the base behind a
/// [`ssmg_ros2::testing::SimRobot`], the navigator behind a `RosDriver`. Returns each
/// subtask's end, step count and where the base stopped, and the base's trajectory.
fn over_dds(
    ep: &ssmg_sim::sim::Episode,
    nav: &mut ssmg_policy::Navigator,
    base: ssmg_sim::sim::SimBase,
    camera: ssmg_sim::sim::Camera,
    detections: Option<OverDdsDetections>,
) -> OverDds {
    use ssmg_policy::Driver;
    use ssmg_ros2::driver::{DriverConfig, RosDriver};
    use ssmg_ros2::node::{NodeConfig, RosNode};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    let base = Arc::new(Mutex::new(base));
    let stop = Arc::new(AtomicBool::new(false));
    let (robot_detector, topic_detector) = match detections {
        Some(d) => (Some(d.robot), Some(d.navigator)),
        None => (None, None),
    };
    let with_detections = topic_detector.is_some();
    let robot = std::thread::spawn({
        let (base, stop) = (base.clone(), stop.clone());
        move || {
            let mut robot = ssmg_ros2::testing::SimRobot::new(base, camera, 0).unwrap();
            if let Some(d) = robot_detector {
                robot = robot.with_detector(d).unwrap();
            }
            robot.run(&stop).unwrap();
        }
    });
    // The robot's writers are reliable: read them so (qos.sensors: reliable).
    let mut config = NodeConfig {
        qos: ssmg_ros2::node::QosConfig {
            sensors: ssmg_ros2::node::SensorReliability::Reliable,
            sensor_depth: 10,
        },
        ..NodeConfig::default()
    };
    if with_detections {
        // A frame waits for its detections as long as for its pose: the loop is
        // lock-stepped, nothing is late but by the transport.
        config.perception.detector = Some(ssmg_ros2::node::DetectorChoice::Topic(
            ssmg_ros2::detections::DetectorConfig {
                wait_s: 1.0,
                ..ssmg_ros2::detections::DetectorConfig::default()
            },
        ));
    }
    let node = RosNode::new(config, spec(), MemoryConfig::default()).unwrap();
    let mut driver = RosDriver::new(
        node,
        DriverConfig {
            frame_timeout_s: 20.0,
            ..DriverConfig::default()
        },
    )
    .unwrap();
    if let Some(d) = topic_detector {
        driver = driver.with_detector(d);
    }
    let (mut remote, mut results) = (Vec::new(), Vec::new());
    for goal in &ep.goals {
        nav.next_goal(goal.goal.clone()).unwrap();
        let end = loop {
            let obs = driver.observe().unwrap();
            let out = nav.step(&obs).unwrap();
            driver.act(&out.command).unwrap();
            if let Some(end) = out.end {
                break end;
            }
        };
        results.push(nav.result(end));
        let at = base.lock().unwrap().pose().position();
        remote.push((end, nav.steps(), at));
    }
    stop.store(true, Ordering::Relaxed);
    robot.join().unwrap();
    let remote_poses = base.lock().unwrap().trajectory().to_vec();
    (remote, remote_poses, driver.node().stats(), results)
}

#[test]
fn a_navigator_drives_the_gridworld_over_dds_as_it_does_in_process() {
    use ssmg_policy::{NavigatorConfig, PurePursuit, SubtaskEnd};
    use ssmg_sim::sim::{
        BaseNoise, EpisodeNavigator, GoalKind, NoObserver, SimBase, SimConfig, SimReasoner,
        make_episode, run_episode,
    };
    use std::sync::Arc;
    if rerun_in_private_network("a_navigator_drives_the_gridworld_over_dds_as_it_does_in_process") {
        return;
    }
    let world =
        Arc::new(ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 11).unwrap());
    let sim = SimConfig::at(160, 120).unwrap();
    let ep = make_episode(world.clone(), 5, 2, &[GoalKind::Object], &sim.camera).unwrap();
    let seed = 5;
    let config = NavigatorConfig {
        step_budget: 300,
        ..NavigatorConfig::default()
    };
    let navigator = |base: &SimBase| {
        let reasoner = Box::new(SimReasoner::new(
            seed,
            ssmg_sim::sim::ReasonerQuality::STRONG,
        ));
        EpisodeNavigator::new(&world, base, &sim, reasoner, seed)
            .config(config.clone())
            .controller(Box::new(PurePursuit::default()))
            .build()
            .unwrap()
    };
    // In process.
    let mut base = SimBase::new(
        world.clone(),
        sim.camera,
        ep.start,
        BaseNoise::default(),
        seed,
    );
    let mut nav = navigator(&base);
    let local = run_episode(&ep, &mut nav, &mut base, &sim, &mut NoObserver).unwrap();
    let local_poses = base.trajectory().to_vec();
    // Over DDS: the same base behind topics, the same navigator behind a RosDriver.
    let base = SimBase::new(
        world.clone(),
        sim.camera,
        ep.start,
        BaseNoise::default(),
        seed,
    );
    let mut nav = navigator(&base);
    let (remote, remote_poses, _, _) = over_dds(&ep, &mut nav, base, sim.camera, None);
    let remote: Vec<(SubtaskEnd, u32)> = remote.iter().map(|r| (r.0, r.1)).collect();
    let local_ends: Vec<(SubtaskEnd, u32)> = local
        .iter()
        .map(|r| {
            let end = if r.end == "stopped" {
                SubtaskEnd::Stopped
            } else {
                SubtaskEnd::BudgetExhausted
            };
            (end, r.steps)
        })
        .collect();
    eprintln!("in process: {local_ends:?}\nover DDS: {remote:?}");
    assert_eq!(remote, local_ends);
    // Not a trivial episode: a subtask succeeds.
    assert!(local.iter().any(|r| r.success), "{local:?}");
    // The same path, step for step (the DDS run ends on one more zero twist per stop).
    let moved = |t: &[ssmg_policy::Pose2]| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = t.iter().map(|p| (p.x_m, p.y_m)).collect();
        v.dedup();
        v
    };
    let (a, b) = (moved(&local_poses), moved(&remote_poses));
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(&b) {
        assert!(
            (p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9,
            "{p:?} vs {q:?}"
        );
    }
}

/// The gridworld's navigator with `detector` in place of the simulated one, the
/// velocity controller and the safety filter (as `ssmg ros2` drives a robot).
fn sim_navigator(
    world: &ssmg_sim::world::World,
    base: &ssmg_sim::sim::SimBase,
    sim: &ssmg_sim::sim::SimConfig,
    seed: u64,
    config: &ssmg_policy::NavigatorConfig,
    detector: Box<dyn ssmg_map::Detector + Send>,
) -> ssmg_policy::Navigator {
    use ssmg_policy::{Models, Navigator, PurePursuit, SafetyConfig, SafetyFilter};
    use ssmg_sim::sim::{ReasonerQuality, SimReasoner, perception_for};
    let (_, scorer, captioner) = perception_for(world, base, sim, seed);
    let models = Models {
        detector,
        scorer: Box::new(scorer),
        captioner: Box::new(captioner),
        reasoner: Box::new(SimReasoner::new(seed, ReasonerQuality::STRONG)),
    };
    let e = world.spec();
    let o = e.origin_xy();
    let spec = GridSpec::new(
        e.resolution_m(),
        [o[0] - 2.0, o[1] - 2.0],
        e.width() + 80,
        e.height() + 80,
    )
    .unwrap();
    Navigator::new(
        config.clone(),
        spec,
        models,
        Box::new(PurePursuit::default()),
        Box::new(ssmg_plan::LongHorizon::default()),
    )
    .unwrap()
    .with_safety(SafetyFilter::new(SafetyConfig::default()).unwrap())
}

#[test]
fn the_robots_box_detections_over_dds_map_its_objects_as_in_process() {
    // The robot's detector publishes boxes (no masks) as vision_msgs/Detection2DArray;
    // the node pairs them with the frames and the navigator masks them from depth. It
    // maps as many objects as the same navigator in process on the same detector's
    // boxes (15 in process, 17 over DDS, when the renderer was fixed). Their successes are not compared: the gridworld's
    // velocity control, which a robot behind twists needs, finds 1 or 2 of these ten in
    // 300 steps either way (a base wedged against what it has not seen: docs/
    // decisions.md), and one lucky goal flips a comparison of such counts.
    //
    // Regression: the node's drive mode made a new pairer without the detection
    // stream, so no frame had detections and nothing was ever found.
    use ssmg_map::{BoxMaskConfig, BoxMasker, BoxesOnly, Detector};
    use ssmg_policy::{NavigatorConfig, SubtaskEnd};
    use ssmg_ros2::detections::TopicDetector;
    use ssmg_sim::sim::{
        BaseNoise, GoalKind, NoObserver, SimBase, SimConfig, make_episode, perception_for,
        run_episode,
    };
    use std::sync::Arc;
    if rerun_in_private_network("the_robots_box_detections_over_dds_map_its_objects_as_in_process")
    {
        return;
    }
    let world =
        Arc::new(ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 11).unwrap());
    let sim = SimConfig::at(160, 120).unwrap();
    let ep = make_episode(world.clone(), 7, 10, &[GoalKind::Object], &sim.camera).unwrap();
    assert_eq!(ep.goals.len(), 10);
    let seed = 7;
    let config = NavigatorConfig {
        step_budget: 300,
        ..NavigatorConfig::default()
    };
    let navigator = |base: &SimBase, detector: Box<dyn Detector + Send>| {
        sim_navigator(&world, base, &sim, seed, &config, detector)
    };
    let masks = BoxMaskConfig::default();
    let new_base = || {
        SimBase::new(
            world.clone(),
            sim.camera,
            ep.start,
            BaseNoise::default(),
            seed,
        )
    };
    // In process, on the simulated detector's boxes masked from depth.
    let mut base = new_base();
    let boxes = BoxesOnly::new(
        perception_for(&world, &base, &sim, seed).0,
        BoxMasker::new(masks).unwrap(),
    );
    let mut nav = navigator(&base, Box::new(boxes));
    let local = run_episode(&ep, &mut nav, &mut base, &sim, &mut NoObserver).unwrap();
    let local_found = local.iter().filter(|r| r.success).count();
    let local_objects = nav.memory().objects().iter().count();
    // Over DDS: the same detector behind the robot's topic.
    let base = new_base();
    let robot = Box::new(perception_for(&world, &base, &sim, seed).0);
    let topic = TopicDetector::new(masks).unwrap();
    let mut nav = navigator(&base, Box::new(topic.clone()));
    let (remote, _, stats, results) = over_dds(
        &ep,
        &mut nav,
        base,
        sim.camera,
        Some(OverDdsDetections {
            robot,
            navigator: topic,
        }),
    );
    // The robot's boxes became objects in the navigator's memory, about as many as in
    // process (the base's path over DDS differs: frames come at the topics' pace).
    let remote_objects = nav.memory().objects().iter().count();
    assert!(
        remote_objects * 10 >= local_objects * 8 && local_objects > 0,
        "{remote_objects} objects over DDS against {local_objects} in process"
    );
    let truth = world.navigable();
    let remote_found = remote
        .iter()
        .zip(&ep.goals)
        .filter(|((end, _, at), goal)| {
            *end == SubtaskEnd::Stopped
                && ep.geodesic_to_nearest(Some(&truth), *at, &goal.viewpoints)
                    <= sim.success_radius_m + 1e-4
        })
        .count();
    // Each success over DDS reports itself found, with the goal's category.
    for (((end, _, at), goal), r) in remote.iter().zip(&ep.goals).zip(&results) {
        let success = *end == SubtaskEnd::Stopped
            && ep.geodesic_to_nearest(Some(&truth), *at, &goal.viewpoints)
                <= sim.success_radius_m + 1e-4;
        if success {
            assert!(
                matches!(r, ssmg_policy::SubtaskResult::Found { category, .. } if *category == goal.goal.category),
                "{r:?} for {}",
                goal.goal.category
            );
        }
        if *end == SubtaskEnd::BudgetExhausted {
            assert_eq!(*r, ssmg_policy::SubtaskResult::Budget);
        }
    }
    let n = ep.goals.len();
    eprintln!(
        "object goals found: {local_found} of {n} in process, {remote_found} of {n} over DDS; objects mapped {local_objects} and {remote_objects}; {:?}; {remote:?}",
        stats.detections
    );
    // Every frame met its array; the robot's detector saw objects.
    let d = stats.detections;
    assert!(
        d.arrays > 0 && d.boxes > 0 && d.frames_without == 0,
        "{d:?}"
    );
}

#[test]
fn the_bag_reads_the_same_in_ssmg_as_in_mcap_ros2_support() {
    // Two readers that share no code: ssmg's (the mcap crate and its own CDR types) and
    // Foxglove's mcap-ros2-support, which decodes from the schema text in the bag.
    let d = drive("mcap-ros2", 6);
    let bag = bag_file(&write_bag(&d.manifest));
    let theirs = peer("read_bag.py", &json!({ "mcap": bag }));
    let bytes = std::fs::read(&bag).unwrap();
    let stamp = |h: &Header| json!([h.stamp.sec, h.stamp.nanosec, h.frame_id]);
    let join = |a: Value, rest: Value| {
        let mut v = a.as_array().unwrap().clone();
        v.extend(rest.as_array().unwrap().iter().cloned());
        Value::Array(v)
    };
    let mut ours = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap().name.clone();
        let s = match schema.as_str() {
            "sensor_msgs/msg/Image" => {
                let i: Image = msg::decode(&m.data).unwrap();
                join(
                    stamp(&i.header),
                    json!([i.height, i.width, i.encoding, i.step, i.data.0.len()]),
                )
            }
            "sensor_msgs/msg/CameraInfo" => {
                let c: CameraInfo = msg::decode(&m.data).unwrap();
                join(stamp(&c.header), json!([c.height, c.width, c.k.to_vec()]))
            }
            "tf2_msgs/msg/TFMessage" => {
                let t: TfMessage = msg::decode(&m.data).unwrap();
                Value::Array(
                    t.transforms
                        .iter()
                        .map(|t| {
                            let (p, q) = (&t.transform.translation, &t.transform.rotation);
                            join(
                                stamp(&t.header),
                                json!([t.child_frame_id, [p.x, p.y, p.z], [q.x, q.y, q.z, q.w]]),
                            )
                        })
                        .collect(),
                )
            }
            _ => Value::Null,
        };
        ours.push(json!([m.channel.topic, m.log_time, s]));
    }
    assert_eq!(ours.len(), 6 * 3 + 2, "{ours:?}");
    assert_eq!(Value::Array(ours), theirs);
    let _ = std::fs::remove_dir_all(&d.dir);
}

/// A camera carried by hand through a generated house: the frames as files (colour
/// and depth as `sensor` gives them; `no_reading` replaces the sensor's no-reading
/// pixels), and each frame's pose and true depth.
struct Handheld {
    dir: PathBuf,
    manifest: Value,
    truth: Vec<(nalgebra::Isometry3<f64>, ssmg_map::DepthImage)>,
    world: ssmg_sim::world::World,
    intrinsics: ssmg_map::PinholeIntrinsics,
}

fn handheld(
    name: &str,
    frames: usize,
    sensor: ssmg_sim::sim::DepthSensor,
    no_reading: f32,
) -> Handheld {
    use ssmg_sim::sim::{Camera, DepthNoise, HandheldMotion, handheld_path};
    let world = ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 4).unwrap();
    // A Kinect's field of view, 57 degrees across.
    let camera = Camera {
        intrinsics: ssmg_map::PinholeIntrinsics::from_hfov(160, 120, 57f32.to_radians()).unwrap(),
        height_m: 1.35,
        max_range_m: 12.0,
    };
    let path = handheld_path(&world, &HandheldMotion::default(), frames, 5);
    let noise = DepthNoise::of(sensor, 5);
    let dir = scratch(name);
    let (mut entries, mut truth) = (Vec::new(), Vec::new());
    for (i, pose) in path.iter().enumerate() {
        let mut render = camera.render_posed(&world, pose).unwrap();
        truth.push((*pose, render.depth.clone()));
        if let Some(n) = &noise {
            n.apply(&mut render, &world);
        }
        let rgb = dir.join(format!("{i}.rgb"));
        let depth = dir.join(format!("{i}.depth"));
        std::fs::write(&rgb, render.rgb.data()).unwrap();
        let bytes: Vec<u8> = render
            .depth
            .data()
            .iter()
            .flat_map(|&d| if d.is_nan() { no_reading } else { d }.to_le_bytes())
            .collect();
        std::fs::write(&depth, bytes).unwrap();
        let (t, q) = (pose.translation.vector, pose.rotation.quaternion());
        entries.push(
            json!({"stamp_ns": 1_700_000_000_000_000_000i64 + i as i64 * 33_333_333,
                            "rgb": rgb, "depth": depth,
                            "camera_pose": [t.x, t.y, t.z, q.i, q.j, q.k, q.w]}),
        );
    }
    let k = camera.intrinsics;
    let manifest = json!({
        "out": dir.join("bag"),
        "frames": entries,
        "depth_encoding": if no_reading.is_nan() { "16UC1" } else { "32FC1" },
        "camera": {"width": k.width(), "height": k.height(), "fx": k.fx(), "fy": k.fy(),
                   "cx": k.cx(), "cy": k.cy(), "height_m": camera.height_m},
    });
    Handheld {
        dir,
        manifest,
        truth,
        world,
        intrinsics: k,
    }
}

/// What the true rays saw, on `spec`: every cell a ray crossed inside the obstacle
/// band (up to its surface, or to the 5 m range), and the cells of the surfaces in
/// the band they ended on.
fn seen_by(h: &Handheld, spec: &GridSpec) -> (Vec<bool>, Vec<bool>) {
    let (mut free, mut hit) = (vec![false; spec.len()], vec![false; spec.len()]);
    let k = &h.intrinsics;
    for (pose, depth) in &h.truth {
        for v in (0..k.height()).step_by(3) {
            for u in (0..k.width()).step_by(3) {
                let d = depth.get(u, v).unwrap();
                let end = if d.is_finite() {
                    f64::from(d).min(5.0)
                } else {
                    5.0
                };
                let ray = pose.rotation
                    * nalgebra::Vector3::new(
                        f64::from(k.normalized_x(u)),
                        f64::from(k.normalized_y(v)),
                        1.0,
                    );
                let o = pose.translation.vector;
                let steps = (end * ray.norm() / 0.025).ceil() as usize;
                for i in 0..=steps {
                    let p = o + ray * (end * i as f64 / steps.max(1) as f64);
                    if !(0.0..=1.44).contains(&p.z) {
                        continue;
                    }
                    if let Some(i) = spec
                        .cell_of(nalgebra::Point2::new(p.x, p.y))
                        .and_then(|c| spec.index(c))
                    {
                        free[i] = true;
                    }
                }
                let p = o + ray * end;
                if d.is_finite()
                    && f64::from(d) <= 5.0
                    && (0.1..=1.44).contains(&p.z)
                    && let Some(i) = spec
                        .cell_of(nalgebra::Point2::new(p.x, p.y))
                        .and_then(|c| spec.index(c))
                {
                    hit[i] = true;
                }
            }
        }
    }
    (free, hit)
}

/// The share of the map's free cells outside the seen space grown by 0.3 m, and the
/// share of seen obstacle cells the map has occupied within a cell.
fn against_truth(h: &Handheld, memory: &Memory) -> (f64, f64) {
    let occ = memory.occupancy();
    let spec = *occ.spec();
    let (free, hit) = seen_by(h, &spec);
    let seen: Vec<bool> = free.iter().zip(&hit).map(|(a, b)| *a || *b).collect();
    let seen = ssmg_map::Grid::from_vec(spec, seen).unwrap();
    let near = ssmg_map::distance_transform_m(&seen);
    let states = occ.state_grid();
    let map_free: Vec<usize> = (0..spec.len())
        .filter(|&i| states.data()[i] == ssmg_map::CellState::Free)
        .collect();
    let outside = map_free.iter().filter(|&&i| near.data()[i] > 0.3).count();
    let obstacles = h.world.obstacles();
    let (mut found, mut truth) = (0usize, 0usize);
    for (i, _) in hit.iter().enumerate().filter(|(_, h)| **h) {
        let c = spec.cell_at(i);
        if !obstacles
            .at_point(spec.cell_center(c))
            .copied()
            .unwrap_or(false)
        {
            continue;
        }
        truth += 1;
        let occupied_near = (-1i64..=1).any(|dy| {
            (-1i64..=1).any(|dx| {
                let (x, y) = (c.ix as i64 + dx, c.iy as i64 + dy);
                x >= 0
                    && y >= 0
                    && occ.state(ssmg_map::Cell::new(x as usize, y as usize))
                        == Some(ssmg_map::CellState::Occupied)
            })
        });
        found += usize::from(occupied_near);
    }
    assert!(
        map_free.len() > 500 && truth > 100,
        "{} free, {truth} obstacle cells",
        map_free.len()
    );
    (
        outside as f64 / map_free.len() as f64,
        found as f64 / truth as f64,
    )
}

#[test]
fn a_handheld_structured_light_bag_maps_what_the_sensor_saw_and_nothing_else() {
    // A Kinect's holes (dark and shiny surfaces, depth edges, beyond 4.5 m), noise and
    // quantisation growing with distance, 65535 outliers and colour off the depth, in
    // 16UC1 (0: no reading); the camera walked, rolled, pitched and bobbed.
    let h = handheld(
        "handheld",
        150,
        ssmg_sim::sim::DepthSensor::StructuredLight,
        f32::NAN,
    );
    let bag = write_bag(&h.manifest);
    let (memory, stats) = replayed(&bag, &Topics::default()).unwrap();
    assert_eq!((stats.frames, stats.skipped), (150, 0), "{stats:?}");
    let (outside, found) = against_truth(&h, &memory);
    eprintln!(
        "free outside what was seen: {:.2} %, obstacles found: {:.2} %",
        outside * 100.0,
        found * 100.0
    );
    assert!(
        outside <= 0.05,
        "{:.1} % of the free cells lie outside what the sensor saw",
        outside * 100.0
    );
    assert!(
        found >= 0.95,
        "{:.1} % of the obstacles found",
        found * 100.0
    );
    // The old rule, no reading read as nothing within range, on the same frames.
    let old = handheld(
        "handheld-old",
        150,
        ssmg_sim::sim::DepthSensor::StructuredLight,
        f32::INFINITY,
    );
    let (memory, _) = replayed(&write_bag(&old.manifest), &Topics::default()).unwrap();
    let (outside_old, _) = against_truth(&old, &memory);
    eprintln!("with no reading as free: {:.2} %", outside_old * 100.0);
    assert!(
        outside_old > 2.0 * outside,
        "{outside_old} against {outside}"
    );
    let _ = std::fs::remove_dir_all(&h.dir);
    let _ = std::fs::remove_dir_all(&old.dir);
}

#[test]
fn regression_a_far_transform_in_one_frame_skips_that_frame_with_its_reason() {
    // A transform at (770, 770) m in frame 3 of 6 stopped the whole replay (exit 2, no
    // outputs, no topic or stamp named), and before that grew the map to gigabytes.
    let d = drive("far", 6);
    let mut manifest = d.manifest.clone();
    manifest["frames"][3]["base"] = json!([770.0, 770.0, 0.0]);
    let bag = write_bag(&manifest);
    let (memory, stats) = replayed(&bag, &Topics::default()).unwrap();
    assert_eq!((stats.frames, stats.skipped), (5, 1), "{stats:?}");
    assert_eq!(stats.skipped_by.get("refused"), Some(&1), "{stats:?}");
    assert!(
        stats.first_skips[0]
            .contains("depth image at 1700000000.200 s skipped: refused by the map")
            && stats.first_skips[0].contains("outside the map's extent"),
        "{stats:?}"
    );
    let s = memory.occupancy().spec();
    assert!(s.width() <= 4001 && s.height() <= 4001, "{s:?}");
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn regression_a_first_frame_no_grid_can_hold_is_skipped_and_the_map_starts_at_the_next() {
    // A first frame posed at 1.7e308 m, finite but past any grid's origin, ended the
    // replay (and would have stopped the live node, which makes its map the same way).
    let d = drive("huge-first", 4);
    let mut manifest = d.manifest.clone();
    manifest["frames"][0]["base"] = json!([1.7e308, 0.0, 0.0]);
    let (memory, stats) = replayed(&write_bag(&manifest), &Topics::default()).unwrap();
    assert_eq!((stats.frames, stats.skipped), (3, 1), "{stats:?}");
    assert_eq!(stats.skipped_by.get("refused"), Some(&1), "{stats:?}");
    assert!(stats.memory.free_cells > 0, "{stats:?}");
    let c = memory.occupancy().spec().origin_xy();
    assert!(
        c[0].abs() < 1e3 && c[1].abs() < 1e3,
        "the map is made at the next frame: {c:?}"
    );
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn regression_an_unusable_camera_info_is_counted_and_named_not_passed_over() {
    // A camera info with fx = 1e-3 (wider than 170 degrees) was dropped without a word:
    // every frame was skipped for want of a camera info and nothing said why.
    let d = drive("bad-info", 4);
    let mut manifest = d.manifest.clone();
    manifest["camera"]["fx"] = json!(1e-3);
    let (_, stats) = replayed(&write_bag(&manifest), &Topics::default()).unwrap();
    assert_eq!(stats.frames, 0, "{stats:?}");
    assert_eq!(
        stats.skipped_by.get("no_camera_info"),
        Some(&4),
        "{stats:?}"
    );
    assert_eq!(stats.unusable, 1, "{stats:?}");
    assert_eq!(stats.first_unusable.len(), 1, "{stats:?}");
    assert!(
        stats.first_unusable[0].starts_with("/camera/color/camera_info at 1700000000.000 s"),
        "{stats:?}"
    );
    let _ = std::fs::remove_dir_all(&d.dir);
}

#[test]
fn regression_metadata_may_name_only_regular_files_inside_the_bag_each_once() {
    use ssmg_ros2::bag::bag_files;
    let d = drive("meta", 4);
    let bag = write_bag(&d.manifest);
    let mcap = bag_file(&bag);
    let name = mcap.file_name().unwrap().to_str().unwrap().to_owned();
    let meta = |files: &[&str]| {
        let list: Vec<String> = files.iter().map(|f| format!("    - {f}")).collect();
        std::fs::write(
            bag.join("metadata.yaml"),
            format!(
                "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths:\n{}\n",
                list.join("\n")
            ),
        )
        .unwrap();
    };
    std::os::unix::fs::symlink("/dev/zero", bag.join("zero.mcap")).unwrap();
    std::fs::write(d.dir.join("outside.mcap"), b"x").unwrap();
    for (files, why) in [
        (vec!["/dev/zero"], "outside the bag's folder"),
        (vec!["zero.mcap"], "outside the bag's folder"),
        (vec!["../outside.mcap"], "outside the bag's folder"),
        (vec![name.as_str(), name.as_str()], "twice"),
        (vec!["missing.mcap"], "missing.mcap"),
    ] {
        meta(&files);
        let e = bag_files(&bag).unwrap_err().to_string();
        assert!(e.contains(why), "{files:?}: {e}");
        assert_eq!(e.lines().count(), 1);
    }
    // A FIFO listed is refused, not opened (opening one waits for a writer).
    let fifo = bag.join("pipe.mcap");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    meta(&["pipe.mcap"]);
    let e = bag_files(&bag).unwrap_err().to_string();
    assert!(e.contains("not a regular file"), "{e}");
    // A large file without the magic is refused after 8 bytes.
    let sparse = bag.join("sparse.mcap");
    let f = std::fs::File::create(&sparse).unwrap();
    f.set_len(7 << 30).unwrap();
    meta(&["sparse.mcap"]);
    let started = std::time::Instant::now();
    let e = replayed(&bag, &Topics::default()).unwrap_err().to_string();
    assert!(e.contains("no MCAP magic"), "{e}");
    assert!(started.elapsed().as_secs() < 5);
    std::fs::remove_file(&sparse).unwrap();
    // Listed once, it reads.
    meta(&[name.as_str()]);
    assert_eq!(bag_files(&bag).unwrap().len(), 1);
    let _ = std::fs::remove_dir_all(&d.dir);
}

/// The process's peak resident memory, bytes (Linux).
fn peak_rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map_or(0, |kb| kb * 1024)
}

#[test]
fn a_flood_of_hostile_messages_on_every_topic_never_stops_the_node() {
    use ssmg_ros2::node::{NodeConfig, RosNode};
    use std::sync::atomic::Ordering;
    if rerun_in_private_network("a_flood_of_hostile_messages_on_every_topic_never_stops_the_node") {
        return;
    }
    // 30 s of good frames at 15 Hz with, between them, as many hostile messages as the
    // peer can send: far and broken transforms, a static loop, camera infos in the
    // wrong unit, images claiming 60000 x 60000 pixels, wrong encodings and sizes, cut
    // messages, garbage goals.
    let d = drive("flood", 45);
    let config = NodeConfig {
        publish_period_s: 0.25,
        stale_after_s: 2.0,
        ..NodeConfig::default()
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let node = std::thread::spawn({
        let stop = stop.clone();
        move || {
            let mut node = RosNode::new(config, spec(), MemoryConfig::default()).unwrap();
            let mut kinds = std::collections::BTreeMap::<String, u64>::new();
            let stats = node
                .run(None, &stop, |e| {
                    let s = e.to_string();
                    let kind = s.split(':').next().unwrap_or_default().to_owned();
                    *kinds.entry(kind).or_default() += 1;
                })
                .unwrap();
            (stats, kinds)
        }
    });
    let mut manifest = d.manifest.clone();
    manifest["hz"] = json!(15.0);
    manifest["listen_s"] = json!(0.0);
    manifest["flood_s"] = json!(30.0);
    let got = peer("dds_peer.py", &manifest);
    stop.store(true, Ordering::Relaxed);
    let (stats, kinds) = node.join().unwrap();
    let peak = peak_rss_bytes();
    eprintln!(
        "peer: {got}\nnode: {stats:?}\nevents by topic: {kinds:?}\npeak RSS: {} MB",
        peak >> 20
    );
    let sent = got["sent"].as_u64().unwrap();
    assert!(got["hostile"].as_u64().unwrap() > 10 * sent, "{got}");
    // Status on its period throughout (0.25 s; the peer reads every few ms).
    assert!(got["statuses"].as_u64().unwrap() >= 100, "{got}");
    assert!(got["max_status_gap_s"].as_f64().unwrap() < 1.0, "{got}");
    // The good frames are integrated.
    assert!(
        stats.frames * 10 >= sent * 9,
        "{} of {sent} frames integrated: {stats:?}",
        stats.frames
    );
    assert!(stats.memory.free_cells > 1000, "{stats:?}");
    // The map stayed within its extent, and the process within its memory.
    assert!(peak < 1 << 30, "peak RSS {} MB", peak >> 20);
    let _ = std::fs::remove_dir_all(&d.dir);
}
