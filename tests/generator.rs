//! The key-action generator on a small procedural dataset: token layout round trip, a tiny model
//! that overfits a few windows and reproduces them when sampled, resume = uninterrupted run,
//! NaN stop, seeded sampling, and generated folders the dataset loader reads.

mod gpu_common;

use gpu_common::gpu;
use hoi_gpu::data::dataset::{Dataset, DatasetInfo, Split, SplitName, WINDOW_LEN};
use hoi_gpu::data::synth::write_dataset;
use hoi_gpu::diffusion::condition::canonical_window;
use hoi_gpu::diffusion::generate::{decode_window, GenerateOptions};
use hoi_gpu::diffusion::sampler::{sample_tokens, Sampler};
use hoi_gpu::diffusion::samples::{fit_normalizer, ObjectGeometry, SampleSource, TextTable};
use hoi_gpu::diffusion::generator::ConditionBatch;
use hoi_gpu::diffusion::tokens::{encode_tokens, TokenLayout, TOKEN_DIM};
use hoi_gpu::gpu::Checkpoint;
use hoi_gpu::motion::features::FRAME_DIM;
use hoi_gpu::motion::keyactions::{default_joint_weights, extract, reconstruction_error, ExtractOptions, DEFAULT_THRESHOLD_M};
use hoi_gpu::pipeline::baseline::CONDITION_FRAMES;
use hoi_gpu::geometry::objects::object;
use hoi_gpu::motion::features::{Frame, OBJ_POS};
use hoi_gpu::pipeline::generate::{generate_from_dataset, generate_spec, load_model, objects_of, parse_spec, spec_meta, write_generated, Span};
use hoi_gpu::pipeline::train_generator::{train_generator, TrainOptions, CHECKPOINT_FILE, MODEL_FILE};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// 17 procedural sequences (one per subject; 15 train, 2 test), written once.
fn dataset() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        write_dataset(dir.path(), 3, 17, &|| {}).expect("synth");
        dir
    })
    .path()
}

/// Two train sequences and one test sequence of the procedural data: few windows to overfit.
fn tiny_dataset() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let full = Dataset::open(dataset()).expect("open");
        let mut train = Split::default();
        for i in 0..2 {
            train.push(full.train.sequences[i].clone(), full.train.sequence_frames(i)).expect("push");
        }
        let mut test = Split::default();
        test.push(full.test.sequences[0].clone(), full.test.sequence_frames(0)).expect("push");
        let objects: Vec<(String, String)> = train.sequences.iter().chain(&test.sequences)
            .map(|m| (m.object.clone(), std::fs::read_to_string(full.object_path(&m.object)).expect("obj")))
            .collect();
        let dir = tempfile::tempdir().expect("tempdir");
        let info = DatasetInfo { generator: "test".into(), seed: Some(3), split_rule: "first sequences".into(), counts: Default::default() };
        Dataset::write(dir.path(), info, &train, &test, &objects).expect("write");
        dir
    })
    .path()
}

fn options(data: &Path, out: &Path, steps: usize) -> TrainOptions {
    TrainOptions {
        data: data.to_path_buf(), out: out.to_path_buf(), config: "d32".into(), steps: Some(steps), minutes: None, batch: 4, seed: 5,
        layout: TokenLayout::DEFAULT, stride: 1000, lr: 1e-3, max_grad_norm: 1.0, checkpoint_every: 2, eval_every: 2, text_encoder: "builtin".into(),
        init: None, object_weight: 1.0,
    }
}

#[test]
fn tokens_decode_and_interpolate_back_to_the_window_within_the_threshold() {
    let ds = Dataset::open(dataset()).unwrap();
    let windows = ds.train.windows(WINDOW_LEN, 40);
    let normalizer = fit_normalizer(&ds.train, &windows).unwrap();
    let (mut checked, mut within) = (0, 0);
    for &w in &windows {
        let world = ds.train.window_frames(w);
        let (mut canon, frame) = canonical_window(world).unwrap();
        let frames = TokenLayout::DEFAULT.token_frames(&canon).unwrap();
        assert_eq!(frames.len(), 25);
        assert_eq!(frames[..5], CONDITION_FRAMES);
        assert!(frames[5..].windows(2).all(|p| p[0] < p[1]), "free tokens in time order: {frames:?}");
        normalizer.normalize(&mut canon).unwrap();
        let tokens = encode_tokens(&canon, &frames).unwrap();
        let dense = decode_window(&tokens, &normalizer, &frame, &world[..FRAME_DIM]).unwrap();
        let err = reconstruction_error(world, &dense, &default_joint_weights()).unwrap();
        // Windows whose keys meet the threshold within the 25-token budget must come back within it.
        let opts = ExtractOptions { forced: CONDITION_FRAMES.to_vec(), max_keys: Some(25), ..ExtractOptions::default() };
        let needed = extract(world, &opts).unwrap().len();
        checked += 1;
        if needed < 25 {
            within += 1;
            assert!(err.max_weighted_m <= DEFAULT_THRESHOLD_M + 1e-3, "window {w:?}: weighted error {} m", err.max_weighted_m);
            for &f in &frames {
                assert_eq!(&dense[f * FRAME_DIM + 216..(f + 1) * FRAME_DIM], &world[f * FRAME_DIM + 216..(f + 1) * FRAME_DIM], "contacts of key {f}");
            }
        }
        assert!(err.max_object_m < 0.2, "object error {}", err.max_object_m);
    }
    assert!(within * 2 > checked, "only {within} of {checked} windows fit the budget");
}

#[test]
fn a_tiny_model_overfits_a_few_windows_and_sampling_reproduces_them() {
    let run = tempfile::tempdir().unwrap();
    let mut opts = options(tiny_dataset(), run.path(), 400);
    opts.config = "d128".into();
    opts.checkpoint_every = 400;
    opts.eval_every = 400;
    opts.lr = 3e-3;
    let s = train_generator(gpu(), &opts, false, false).unwrap();
    assert_eq!(s.training_windows, 2);
    let loss = s.final_train_loss.unwrap();
    assert!(loss < 0.09, "final training loss {loss} (it starts near 0.8)");
    // Sample the two training windows and compare with their tokens.
    let model = load_model(gpu(), run.path()).unwrap();
    let ds = Dataset::open(tiny_dataset()).unwrap();
    let geometry = ObjectGeometry::of_dataset(&ds, &[&ds.train]).unwrap();
    let mut enc = model.spec.text_encoder().unwrap();
    let prompts: Vec<String> = ds.train.sequences.iter().map(|m| m.text.clone()).collect();
    let text = TextTable::new(gpu(), enc.as_mut(), &prompts).unwrap();
    let source = SampleSource { split: &ds.train, layout: model.spec.layout, normalizer: &model.spec.normalizer, geometry: &geometry, text: &text };
    let windows = ds.train.windows(WINDOW_LEN, 1000);
    let samples: Vec<_> = windows.iter().map(|&w| source.sample(w, true).unwrap()).collect();
    let inputs: Vec<_> = samples.iter().map(|s| s.inputs.clone()).collect();
    let cond = ConditionBatch::new(gpu(), model.spec.layout, &inputs).unwrap();
    // Each sample is much closer to its own window than the two windows are to each other.
    let cross: f32 = samples[0].tokens.iter().zip(&samples[1].tokens).map(|(a, b)| (a - b).abs()).sum::<f32>() / samples[0].tokens.len() as f32;
    for sampler in [Sampler::Ddpm { steps: 200 }, Sampler::Ddim { steps: 50 }] {
        let out = sample_tokens(&model, model.params(), &cond, sampler, 9).unwrap().to_vec().unwrap();
        for (k, s) in samples.iter().enumerate() {
            let got = &out[k * s.tokens.len()..(k + 1) * s.tokens.len()];
            let err: f32 = got.iter().zip(&s.tokens).map(|(a, b)| (a - b).abs()).sum::<f32>() / got.len() as f32;
            let spread: f32 = s.tokens.iter().map(|v| v.abs()).sum::<f32>() / got.len() as f32;
            assert!(err < 0.4 * cross && err < 0.2 * spread, "{sampler:?}, window {k}: mean token error {err}, windows differ by {cross}, mean |token| {spread}");
            // The free tokens' times come back (the model was never told them): within ~20 frames
            // on average after 400 steps (measured: up to 0.28 of the [-1, 1] range).
            let time_err: f32 = (5..25).map(|t| (got[t * TOKEN_DIM + 220] - s.tokens[t * TOKEN_DIM + 220]).abs()).sum::<f32>() / 20.0;
            assert!(time_err < 0.35, "{sampler:?}, window {k}: mean time error {time_err} (of the [-1, 1] range)");
        }
    }
}

fn tensors(path: &Path) -> Checkpoint {
    Checkpoint::load(path).unwrap()
}

#[test]
fn resume_gives_the_same_weights_as_an_uninterrupted_run_and_nan_stops_cleanly() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    train_generator(gpu(), &options(dataset(), a.path(), 6), false, false).unwrap();
    train_generator(gpu(), &options(dataset(), b.path(), 2), false, false).unwrap();
    let again = train_generator(gpu(), &options(dataset(), b.path(), 2), false, false).unwrap_err().to_string();
    assert!(again.contains("--resume"), "{again}");
    train_generator(gpu(), &options(dataset(), b.path(), 6), true, false).unwrap();
    let (ta, tb) = (tensors(&a.path().join(CHECKPOINT_FILE)), tensors(&b.path().join(CHECKPOINT_FILE)));
    assert_eq!(ta.tensors.len(), tb.tensors.len());
    for (name, t) in &ta.tensors {
        assert_eq!(t.data, tb.tensors[name].data, "tensor {name} differs after resume");
    }
    assert_eq!(tensors(&a.path().join(MODEL_FILE)).tensors, tensors(&b.path().join(MODEL_FILE)).tensors);
    for f in ["curves.json", "curves.mcap", "curves.png", "train.json"] {
        assert!(b.path().join(f).is_file(), "{f} missing");
    }
    // A loss that blows up stops the run with a clear error and keeps the last good checkpoint.
    let before = std::fs::read(b.path().join(CHECKPOINT_FILE)).unwrap();
    let mut wild = options(dataset(), b.path(), 12);
    wild.lr = 1e30;
    let err = train_generator(gpu(), &wild, true, false).unwrap_err().to_string();
    assert!(err.contains("loss became") && err.contains("last good checkpoint"), "{err}");
    let after = std::fs::read(b.path().join(CHECKPOINT_FILE)).unwrap();
    assert!(after == before || tensors(&b.path().join(CHECKPOINT_FILE)).tensors.values().all(|t| t.data.iter().all(|v| v.is_finite())));
}

/// A freshly trained 2-step model (untrained weights are enough for determinism and formats).
fn small_run() -> &'static PathBuf {
    static RUN: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &RUN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        train_generator(gpu(), &options(tiny_dataset(), dir.path(), 2), false, false).unwrap();
        let p = dir.path().to_path_buf();
        (dir, p)
    }).1
}

#[test]
fn init_starts_from_the_given_model_and_refuses_one_of_another_shape() {
    let model = small_run();
    let out = tempfile::tempdir().unwrap();
    let mut opts = options(tiny_dataset(), out.path(), 1);
    opts.seed = 9; // fresh weights of seed 9 would differ everywhere
    opts.lr = 1e-12;
    opts.init = Some(model.clone());
    train_generator(gpu(), &opts, false, false).unwrap();
    let (start, run) = (tensors(&model.join(MODEL_FILE)), tensors(&out.path().join(CHECKPOINT_FILE)));
    for (name, t) in &start.tensors {
        let p = &run.tensors[&format!("param.{name}")].data;
        let worst = t.data.iter().zip(p).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-6, "{name} moved {worst} from the --init weights");
    }
    assert_eq!(start.metadata["generator"], tensors(&out.path().join(MODEL_FILE)).metadata["generator"]);
    let elsewhere = tempfile::tempdir().unwrap();
    let mut other = options(tiny_dataset(), elsewhere.path(), 1);
    other.init = Some(model.clone());
    other.config = "d128".into();
    let err = format!("{:#}", train_generator(gpu(), &other, false, false).unwrap_err());
    assert!(err.contains("--config"), "{err}");
    other.config = "d32".into();
    other.layout = TokenLayout::Dense;
    let err = format!("{:#}", train_generator(gpu(), &other, false, false).unwrap_err());
    assert!(err.contains("layout"), "{err}");
    // The same 25 tokens chosen without w_i: accepted, and the new model records the new rule.
    other.layout = TokenLayout::Keys { tokens: 25, weighted: false };
    train_generator(gpu(), &other, false, false).unwrap();
    assert_eq!(load_model(gpu(), elsewhere.path()).unwrap().spec.layout, other.layout);
}

#[test]
fn the_same_seed_gives_the_same_motion_and_the_output_is_a_readable_dataset() {
    let model = load_model(gpu(), small_run()).unwrap();
    let gt = Dataset::open(tiny_dataset()).unwrap();
    let opts = |seed| GenerateOptions { sampler: Sampler::Ddim { steps: 4 }, seed, batch: 8 };
    let a = generate_from_dataset(gpu(), &model, &gt, SplitName::Test, Span::Window, opts(1)).unwrap();
    let b = generate_from_dataset(gpu(), &model, &gt, SplitName::Test, Span::Window, opts(1)).unwrap();
    let c = generate_from_dataset(gpu(), &model, &gt, SplitName::Test, Span::Window, opts(2)).unwrap();
    assert_eq!(a.frames, b.frames);
    assert_ne!(a.frames, c.frames);
    assert_eq!(a.sequences[0].len, WINDOW_LEN);
    assert_eq!(&a.frames[..FRAME_DIM], gt.test.frame(0, 0), "frame 0 is the given initial state");
    let out = tempfile::tempdir().unwrap();
    write_generated(out.path(), &a, &objects_of(&gt, &a).unwrap(), "test".into(), 1).unwrap();
    let read = Dataset::open(out.path()).unwrap();
    assert_eq!(read.test.frames, a.frames);
    assert_eq!(read.test.sequences[0].text, gt.test.sequences[0].text);
    assert_eq!(read.test.sequences[0].rest_offsets, gt.test.sequences[0].rest_offsets);
    assert!(read.object_path(&read.test.sequences[0].object).is_file());
    // Whole sequences: window by window, as long as the ground truth.
    let whole = generate_from_dataset(gpu(), &model, &gt, SplitName::Test, Span::Whole, opts(1)).unwrap();
    assert_eq!(whole.sequences[0].len, gt.test.sequences[0].len);
    assert!(gt.test.sequences[0].len > WINDOW_LEN, "the test sequence spans several windows");
    assert!(whole.frames.iter().all(|v| v.is_finite()));
}

fn valid_spec() -> serde_json::Value {
    serde_json::json!({
        "text": "Lift the small box, carry it forward and put it down.",
        "object": "smallbox",
        "object_position": [1.0, 0.2],
        "object_yaw": 0.3,
        "human_position": [0.4, 0.1],
        "human_yaw": 0.2,
        "height": 1.7,
        "waypoints": [[1.0, 0.3], [1.2, 0.4], [1.4, 0.5]],
        "goal": [1.5, 0.5, 0.125],
        "frames": 120
    })
}

#[test]
fn a_spec_round_trips_into_a_dataset_folder_and_long_specs_are_continuous() {
    let model = load_model(gpu(), small_run()).unwrap();
    let spec = parse_spec(&valid_spec().to_string(), Path::new("."), &model).unwrap();
    let t = &spec.task;
    assert_eq!(t.frames, 120);
    assert_eq!(t.waypoints.iter().map(|w| w.0).collect::<Vec<_>>(), vec![29, 59, 89]);
    let pelvis = Frame::joint_from_vector(&t.first, 0);
    assert!((pelvis.x - 0.4).abs() < 1e-5 && (pelvis.y - 0.1).abs() < 1e-5, "pelvis {pelvis}");
    let obj = &t.first[OBJ_POS];
    assert!((obj[0] - 1.0).abs() < 1e-6 && (obj[1] - 0.2).abs() < 1e-6);
    let box_half_height = object("smallbox").unwrap().mesh.aabb().1.z;
    assert!((obj[2] - box_half_height).abs() < 1e-5, "object rests on the floor: z {} vs {box_half_height}", obj[2]);
    let opts = GenerateOptions { sampler: Sampler::Ddim { steps: 3 }, seed: 0, batch: 1 };
    let frames = generate_spec(gpu(), &model, &spec, opts).unwrap();
    assert_eq!(frames.len(), 120 * FRAME_DIM);
    assert_eq!(&frames[..FRAME_DIM], &t.first[..]);
    let mut split = Split::default();
    split.push(spec_meta(&spec), &frames).unwrap();
    let out = tempfile::tempdir().unwrap();
    write_generated(out.path(), &split, &[(spec.object_name.clone(), spec.mesh.to_obj_string())], "spec".into(), 0).unwrap();
    let ds = Dataset::open(out.path()).unwrap();
    assert_eq!(ds.test.sequences[0].name, "spec");
    assert_eq!(ds.test.sequences[0].text, t.text);
    assert!((ds.test.sequences[0].skeleton().shape.height_m - 1.7).abs() < 0.02);
    assert_eq!(ds.test.frames, frames);
    // 240 frames: 7 waypoints, two windows and a bit, one continuous sequence.
    let mut long = valid_spec();
    long["waypoints"] = serde_json::json!([[1.0, 0.3], [1.2, 0.4], [1.4, 0.5], [1.6, 0.5], [1.8, 0.5], [2.0, 0.5], [2.2, 0.5]]);
    long["frames"] = serde_json::json!(240);
    let spec = parse_spec(&long.to_string(), Path::new("."), &model).unwrap();
    assert_eq!(spec.task.windows(), 3);
    // Two windows cover 239 frames; the third starts 120 frames before the end, so its frame 119
    // is the goal with its height given (the waypoints then fall on its condition frames).
    assert_eq!((0..3).map(|k| spec.task.window_start(k)).collect::<Vec<_>>(), vec![0, 119, 120]);
    assert_eq!(spec.task.window_joins(), vec![119, 120]);
    let (targets, height_given) = spec.task.window_targets(120);
    assert!(height_given && (targets[3].z - spec.task.goal[2]).abs() < 1e-6, "{targets:?}");
    assert!(!spec.task.window_targets(119).1, "the middle window does not reach the goal");
    let frames = generate_spec(gpu(), &model, &spec, opts).unwrap();
    assert_eq!(frames.len(), 240 * FRAME_DIM);
    assert!(frames.iter().all(|v| v.is_finite()));
    let end = &frames[239 * FRAME_DIM..];
    let goal_error = (glam::Vec3::from_slice(&end[OBJ_POS]) - glam::Vec3::from(spec.task.goal)).length();
    assert!(goal_error < 1e-3, "the last frame's object is {goal_error} m from the goal");
}

#[test]
fn every_malformed_spec_field_is_a_clear_error_naming_it() {
    let model = load_model(gpu(), small_run()).unwrap();
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        ("text", serde_json::json!(null), "field `text`"),
        ("text", serde_json::json!(""), "field `text`"),
        ("object", serde_json::json!("rocket"), "field `object`"),
        ("object", serde_json::json!("missing.obj"), "field `mass`"),
        ("mass", serde_json::json!(3.0), "field `mass`"),
        ("object_position", serde_json::json!([1.0]), "field `object_position`"),
        ("object_yaw", serde_json::json!("left"), "field `object_yaw`"),
        ("human_position", serde_json::json!("here"), "field `human_position`"),
        ("human_yaw", serde_json::json!([0.0]), "field `human_yaw`"),
        ("height", serde_json::json!(4.0), "field `height`"),
        ("waypoints", serde_json::json!([[1.0, 0.3]]), "field `waypoints`"),
        ("waypoints", serde_json::json!([[1.0, 0.3, 2.0], [1.0, 0.3], [1.0, 0.3]]), "field `waypoints`"),
        ("goal", serde_json::json!([1.0, 2.0]), "field `goal`"),
        ("frames", serde_json::json!(150), "field `frames`"),
        ("frames", serde_json::json!(-1), "field `frames`"),
        ("name", serde_json::json!("a/b"), "field `name`"),
        ("colour", serde_json::json!("red"), "unknown spec field `colour`"),
    ];
    for (field, value, expected) in cases {
        let mut spec = valid_spec();
        if value.is_null() {
            spec.as_object_mut().unwrap().remove(field);
        } else {
            spec[field] = value.clone();
        }
        let err = format!("{:#}", parse_spec(&spec.to_string(), Path::new("."), &model).unwrap_err());
        assert!(err.contains(expected), "{field} = {value}: {err}");
    }
    for missing in ["object", "object_position", "human_position", "waypoints", "goal", "frames"] {
        let mut spec = valid_spec();
        spec.as_object_mut().unwrap().remove(missing);
        let err = format!("{:#}", parse_spec(&spec.to_string(), Path::new("."), &model).unwrap_err());
        assert!(err.contains(&format!("field `{missing}` is missing")), "{err}");
    }
    assert!(parse_spec("[1, 2]", Path::new("."), &model).unwrap_err().to_string().contains("JSON object"));
    assert!(parse_spec("{", Path::new("."), &model).unwrap_err().to_string().contains("not valid JSON"));
}

#[test]
fn generate_without_model_uses_the_shipped_model() {
    let out = tempfile::tempdir().unwrap();
    let pred = out.path().join("pred");
    let png = out.path().join("strip.png");
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/specs/carry_smallbox.json");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .args(["generate", "--spec"]).arg(&spec).arg("--out").arg(&pred).args(["--sampler", "ddim", "--steps", "3", "--png"]).arg(&png)
        .output().unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let ds = Dataset::open(&pred).unwrap();
    assert_eq!(ds.test.sequences[0].len, 120);
    assert!(ds.info.split_rule.contains("assets/models/generator"), "{}", ds.info.split_rule);
    assert!(png.is_file());
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .args(["generate", "--model"]).arg(out.path()).arg("--spec").arg(&spec).arg("--out").arg(out.path().join("x")).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no generator model"), "{}", String::from_utf8_lossy(&bad.stderr));
}

#[test]
fn the_weighted_l1_is_the_weighted_mean_of_absolute_errors_and_its_gradient() {
    use hoi_gpu::diffusion::generator::weighted_l1;
    use hoi_gpu::diffusion::tokens::loss_weights;
    use hoi_gpu::gpu::Tensor;
    use hoi_gpu::nn::params::{Graph, ParamStore};
    let gpu = gpu();
    let (rows, w) = (6, loss_weights(20.0));
    let pred: Vec<f32> = (0..rows * TOKEN_DIM).map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0).collect();
    let target: Vec<f32> = (0..rows * TOKEN_DIM).map(|i| ((i * 53 % 89) as f32 / 44.0) - 1.0).collect();
    let mut store = ParamStore::new();
    let id = store.add("pred", Tensor::from_slice(gpu, &[2, 3, TOKEN_DIM], &pred).unwrap()).unwrap();
    let mut g = Graph::training(&store);
    let p = g.param(id);
    let t = g.constant(&Tensor::from_slice(gpu, &[2, 3, TOKEN_DIM], &target).unwrap());
    let loss = weighted_l1(&mut g, &p, &t, &Tensor::from_slice(gpu, &[TOKEN_DIM], &w).unwrap()).unwrap();
    let value = loss.value().to_scalar().unwrap();
    let grads = g.backward(&loss).unwrap();
    let grad = grads.get(id).unwrap().to_vec().unwrap();
    let n = (rows * TOKEN_DIM) as f64;
    let expected: f64 = pred.iter().zip(&target).enumerate().map(|(i, (a, b))| w[i % TOKEN_DIM] as f64 * (a - b).abs() as f64).sum::<f64>() / n;
    assert!((value as f64 - expected).abs() < 1e-5 * expected, "{value} vs {expected}");
    for (i, (a, b)) in pred.iter().zip(&target).enumerate() {
        let e = if a == b { 0.0 } else { w[i % TOKEN_DIM] as f64 * (a - b).signum() as f64 / n };
        assert!((grad[i] as f64 - e).abs() < 1e-7, "gradient {i}: {} vs {e}", grad[i]);
    }
    let err = weighted_l1(&mut Graph::training(&store), &p, &t, &Tensor::from_slice(gpu, &[5], &[1.0; 5]).unwrap()).unwrap_err().to_string();
    assert!(err.contains("loss weights"), "{err}");
}

#[test]
fn a_layout_oracle_is_the_ground_truth_when_dense_and_keeps_its_token_frames_when_keyed() {
    use hoi_gpu::pipeline::eval_generator::layout_oracle_split;
    let ds = Dataset::open(dataset()).unwrap();
    let dense = layout_oracle_split(&ds.test, TokenLayout::Dense).unwrap();
    for i in 0..ds.test.len() {
        let gt = &ds.test.sequence_frames(i)[..WINDOW_LEN * FRAME_DIM];
        let got = dense.sequence_frames(i);
        assert_eq!(got.len(), gt.len());
        assert!(got.iter().zip(gt).all(|(a, b)| (a - b).abs() < 1e-5), "dense oracle of sequence {i} differs from the ground truth");
    }
    for weighted in [true, false] {
        let layout = TokenLayout::Keys { tokens: 25, weighted };
        let keyed = layout_oracle_split(&ds.test, layout).unwrap();
        let gt = &ds.test.sequence_frames(0)[..WINDOW_LEN * FRAME_DIM];
        for f in layout.token_frames(gt).unwrap() {
            let (a, b) = (&keyed.sequence_frames(0)[f * FRAME_DIM..f * FRAME_DIM + 84], &gt[f * FRAME_DIM..f * FRAME_DIM + 84]);
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5), "key frame {f} (weighted {weighted}) is not the ground truth's");
        }
    }
}
