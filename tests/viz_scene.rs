//! MCAP and PNG views of a small hand-built interaction: a body walks along +x, lifts a box held
//! between its palms (hand contact on frames 30..60), and puts it down again.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::io::mcap::{write_sequence, RecordingInfo, SceneWriter, SCENE_TOPIC, TEXT_TOPIC};
use hoi_gpu::io::render::{filmstrip, to_u8, FilmstripOptions, ViewKind};
use hoi_gpu::io::view::{palette, waypoints, MeshRef, SequenceView};
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_ROT_JOINTS};
use std::collections::BTreeMap;
use std::f32::consts::FRAC_PI_2;

const FRAMES: usize = 90;
const FPS: f32 = 30.0;
const BOX_HALF: Vec3 = Vec3::new(0.15, 0.2, 0.15);

fn box_mesh() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let v: Vec<Vec3> = (0..8)
        .map(|i| Vec3::new(if i & 1 == 0 { -1.0 } else { 1.0 }, if i & 2 == 0 { -1.0 } else { 1.0 }, if i & 4 == 0 { -1.0 } else { 1.0 }) * BOX_HALF)
        .collect();
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let t = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    (v, t)
}

fn in_contact(t: usize) -> bool {
    (30..60).contains(&t)
}

/// Arms straight forward, pelvis moving 1 cm/frame along +x; during contact the box sits between
/// the palms, otherwise on the floor 0.4 m ahead of its last position.
fn motion() -> Vec<Frame> {
    let skel = Skeleton::neutral();
    let mut box_rest = Vec3::new(0.55, 0.0, BOX_HALF.z);
    (0..FRAMES)
        .map(|t| {
            let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
            local[joint::LEFT_SHOULDER] = Quat::from_rotation_z(-FRAC_PI_2);
            local[joint::RIGHT_SHOULDER] = Quat::from_rotation_z(FRAC_PI_2);
            let root = Vec3::new(0.01 * t as f32, 0.0, skel.pelvis_rest_height());
            let pose = forward(&skel, root, &local);
            let palms = 0.5 * (pose.positions[joint::LEFT_PALM] + pose.positions[joint::RIGHT_PALM]);
            let obj_pos = if in_contact(t) {
                box_rest = palms.with_z(BOX_HALF.z);
                palms
            } else {
                box_rest
            };
            let c = if in_contact(t) { 1.0 } else { 0.0 };
            Frame {
                obj_pos,
                obj_rot: Mat3::IDENTITY,
                joint_pos: pose.positions,
                joint_rot: pose.rotations.map(Mat3::from_quat),
                contact: [c, c, 1.0, 1.0],
            }
        })
        .collect()
}

fn view<'a>(frames: &'a [Frame], mesh: &'a (Vec<Vec3>, Vec<[u32; 3]>)) -> SequenceView<'a> {
    SequenceView {
        name: "sub1_smallbox_0",
        text: "Lift the small box and put it down.",
        object: "smallbox",
        fps: FPS,
        frames,
        mesh: MeshRef { vertices: &mesh.0, triangles: &mesh.1 },
        waypoints: waypoints(frames),
    }
}

fn info() -> RecordingInfo {
    RecordingInfo { generator: "test motion".into(), seed: Some(42), sequence: Some("sub1_smallbox_0".into()), object: Some("smallbox".into()), extra: BTreeMap::new() }
}

#[test]
fn mcap_round_trip_has_one_scene_per_frame_at_frame_times() {
    let frames = motion();
    let mesh = box_mesh();
    let seq = view(&frames, &mesh);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("seq.mcap");
    let summary = write_sequence(&path, &info(), &seq).expect("write mcap");
    assert_eq!(summary.scenes, FRAMES);
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1, "no temporary file left");

    let bytes = std::fs::read(&path).expect("read");
    let s = mcap::Summary::read(&bytes).expect("summary").expect("has summary");
    let schema_names: Vec<&str> = s.schemas.values().map(|x| x.name.as_str()).collect();
    assert!(schema_names.contains(&"foxglove.SceneUpdate") && schema_names.contains(&"foxglove.Log"), "{schema_names:?}");
    assert!(s.schemas.values().all(|x| x.encoding == "jsonschema"));
    let topic_of: BTreeMap<u16, &str> = s.channels.iter().map(|(id, c)| (*id, c.topic.as_str())).collect();
    let scene_channel = s.channels.values().find(|c| c.topic == SCENE_TOPIC).expect("/scene");
    assert_eq!(scene_channel.message_encoding, "json");
    assert_eq!(scene_channel.schema.as_ref().expect("schema").name, "foxglove.SceneUpdate");
    assert_eq!(scene_channel.metadata.get("fps").map(String::as_str), Some("30"));
    let stats = s.stats.as_ref().expect("statistics");
    assert_eq!(stats.channel_message_counts[&scene_channel.id], FRAMES as u64);

    let meta_index = s.metadata_indexes.iter().find(|m| m.name == "hoi-gpu").expect("metadata record");
    let meta = mcap::read::metadata(&bytes, meta_index).expect("read metadata");
    assert_eq!(meta.metadata["generator"], "test motion");
    assert_eq!(meta.metadata["seed"], "42");
    assert_eq!(meta.metadata["object"], "smallbox");

    let mut scene_times = Vec::new();
    let mut texts = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        assert_eq!(m.log_time, m.publish_time);
        let body: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON body");
        match topic_of[&m.channel.id] {
            SCENE_TOPIC => {
                let t = scene_times.len();
                scene_times.push(m.log_time);
                let ents = body["entities"].as_array().expect("entities");
                let ids: Vec<&str> = ents.iter().map(|e| e["id"].as_str().expect("id")).collect();
                assert_eq!(ids, ["skeleton", "joints", "object", "waypoints", "text"]);
                let stamp = &ents[0]["timestamp"];
                assert_eq!(stamp["sec"].as_u64().expect("sec") * 1_000_000_000 + stamp["nsec"].as_u64().expect("nsec"), m.log_time);
                let line = &ents[0]["lines"][0];
                assert_eq!(line["type"], 2, "LINE_LIST");
                assert_eq!(line["points"].as_array().expect("points").len(), 2 * 23);
                let palm = &ents[1]["spheres"][joint::LEFT_PALM];
                let orange = palette::HAND_CONTACT;
                let is_orange = (palm["color"]["g"].as_f64().expect("g") - orange[1] as f64).abs() < 1e-6;
                assert_eq!(is_orange, in_contact(t), "frame {t}: left palm coloured iff in contact");
                let tri = &ents[2]["triangles"][0];
                assert_eq!(tri["indices"].as_array().expect("indices").len(), 36);
                let x = tri["pose"]["position"]["x"].as_f64().expect("x");
                assert!((x - frames[t].obj_pos.x as f64).abs() < 1e-5, "object posed per frame");
                assert_eq!(ents[3]["spheres"].as_array().expect("waypoints").len(), 3);
            }
            TEXT_TOPIC => texts.push(body["message"].as_str().expect("message").to_string()),
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(texts, ["Lift the small box and put it down."]);
    let expected: Vec<u64> = (0..FRAMES).map(|t| (t as f64 * 1e9 / 30.0).round() as u64).collect();
    assert_eq!(scene_times, expected, "monotone timestamps equal to the frame times");
}

#[test]
fn curves_and_unfinished_or_misplaced_logs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("train.mcap");
    let mut w = SceneWriter::create(&path, &info()).expect("create");
    for step in 0..5u64 {
        w.write_scalar("loss", step * 1_000_000, 1.0 / (step + 1) as f64).expect("scalar");
    }
    assert!(w.write_scalar("loss", 9, f64::NAN).is_err());
    w.finish().expect("finish");
    let bytes = std::fs::read(&path).expect("read");
    let values: Vec<f64> = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .map(|m| {
            let m = m.expect("message");
            assert_eq!(m.channel.topic, "/curves/loss");
            assert_eq!(m.channel.schema.as_ref().expect("schema").name, "hoi_gpu.Scalar");
            serde_json::from_slice::<serde_json::Value>(&m.data).expect("json")["value"].as_f64().expect("value")
        })
        .collect();
    assert_eq!(values, [1.0, 0.5, 1.0 / 3.0, 0.25, 0.2]);

    let dropped = dir.path().join("dropped.mcap");
    let w = SceneWriter::create(&dropped, &info()).expect("create");
    drop(w);
    assert!(!dropped.exists());
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1, "an unfinished log leaves nothing behind");

    let err = SceneWriter::create(&dir.path().join("missing/sub/x.mcap"), &info()).err().expect("missing folder");
    assert!(format!("{err:#}").contains("does not exist"), "{err:#}");

    let frames = motion();
    let bad_mesh = (vec![Vec3::ZERO; 3], vec![[0, 1, 7]]);
    let err = write_sequence(&dir.path().join("bad.mcap"), &info(), &view(&frames, &bad_mesh)).expect_err("bad mesh index");
    assert!(format!("{err:#}").contains("smallbox"), "{err:#}");
    let err = write_sequence(&dir.path().join("empty.mcap"), &info(), &view(&[], &box_mesh())).expect_err("no frames");
    assert!(format!("{err:#}").contains("no frames"), "{err:#}");
}

fn px(img: &hoi_gpu::io::render::Image, p: Vec3) -> [u8; 3] {
    img.pixel(p.x as u32, p.y as u32).expect("inside the image")
}

#[test]
fn filmstrip_pixels_are_where_the_projection_says() {
    let frames = motion();
    let mesh = box_mesh();
    let seq = view(&frames, &mesh);
    let strip = filmstrip(&seq, FilmstripOptions { frames: 6, panel_px: 200 }).expect("render");
    let img = &strip.image;
    assert_eq!((img.width, img.height), (6 * 210 + 10, 60 + 2 * 200 + 20));
    assert_eq!(img.rgb.len(), (img.width * img.height * 3) as usize);
    assert_eq!(img.pixel(0, img.height - 1), Some(to_u8(palette::BACKGROUND)));
    assert_eq!(strip.panels.len(), 12);
    let shown: Vec<usize> = strip.panels.iter().step_by(2).map(|p| p.frame).collect();
    assert_eq!(shown, [0, 18, 36, 53, 71, 89]);

    for panel in &strip.panels {
        let cam = &panel.camera;
        let f = &frames[panel.frame];
        let origin = cam.origin_px;
        assert!(cam.project(f.joint_pos[joint::HEAD]).truncate().cmpge(origin).all());
        assert!(cam.project(f.joint_pos[joint::HEAD]).truncate().cmplt(origin + cam.size_px).all());
        let palm = px(img, cam.project(f.joint_pos[joint::LEFT_PALM]));
        assert_eq!(palm == to_u8(palette::HAND_CONTACT), in_contact(panel.frame), "frame {} {:?}: palm {palm:?}", panel.frame, cam.kind);
        let toe = px(img, cam.project(f.joint_pos[joint::RIGHT_FOOT]));
        assert_eq!(toe, to_u8(palette::FOOT_CONTACT), "feet are in contact in every frame");
        match cam.kind {
            ViewKind::Side => {
                let spine = 0.5 * (f.joint_pos[joint::SPINE1] + f.joint_pos[joint::SPINE2]);
                assert_eq!(px(img, cam.project(spine)), to_u8(palette::BONE_CENTRE), "torso bone");
                let floor = cam.project(Vec3::new(0.0, 0.0, 0.0));
                assert_eq!(img.pixel(origin.x as u32 + 3, floor.y as u32), Some(to_u8(palette::FLOOR)), "floor line");
                let between_grid_lines = ((cam.centre_m.x - 0.75) / 0.5).floor() * 0.5 + 0.25;
                let behind_the_back = cam.project(Vec3::new(between_grid_lines, 0.0, 1.25));
                assert_eq!(px(img, behind_the_back), to_u8(palette::BACKGROUND), "empty background");
                if !in_contact(panel.frame) {
                    let box_px = px(img, cam.project(f.obj_pos - Vec3::Z * 0.05));
                    assert!(box_px[0] > box_px[1] && box_px[1] > box_px[2] && box_px[2] < 150, "object shaded tan: {box_px:?}");
                }
            }
            ViewKind::Top => {
                assert_eq!(px(img, cam.project(f.joint_pos[joint::HEAD])), to_u8(palette::JOINT), "head dot seen from above");
            }
        }
    }

    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("strip.png");
    img.write_png(&path).expect("write png");
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).expect("open")));
    let mut reader = decoder.read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("png data");
    assert_eq!((info.width, info.height), (img.width, img.height));
    assert_eq!(&buf[..info.buffer_size()], &img.rgb[..]);
}

#[test]
fn filmstrip_rejects_bad_options() {
    let frames = motion();
    let mesh = box_mesh();
    let seq = view(&frames, &mesh);
    assert!(filmstrip(&seq, FilmstripOptions { frames: 0, panel_px: 200 }).is_err());
    assert!(filmstrip(&seq, FilmstripOptions { frames: 6, panel_px: 10 }).is_err());
    assert!(filmstrip(&view(&[], &mesh), FilmstripOptions::default()).is_err());
}
