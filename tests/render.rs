//! The renderer end to end (CPU): golden images of a sphere of fluid in a tank, the composite of
//! 2 and 4 in-process ranks (slabs and grids) against one rank for both modes, images during
//! `sph run` only with a `render` node, and `sph render`'s replay of a run's frames.
//!
//! Golden tolerance: PSNR >= 40 dB against the committed PNG (an RMS error of 1 % of the range,
//! 2.6 levels of 8 bits). The renderer is deterministic on one machine (the volume sums each
//! node's particles in a fixed order, rays are independent), so the reference is met exactly
//! there; the margin is for another libm (powf, sqrt of other platforms differ in the last bit,
//! which can move a bisection step and so an edge pixel) — not for a changed image: the test also
//! checks that the same scene with the iso-surface at 0.6 rho0 instead of 0.5 rho0 falls below
//! it. Regenerate the references with `SPH_UPDATE_RENDER_REFERENCE=1` after an intended change.
//!
//! Composite tolerance: every rank samples exactly what one rank samples, so the ranks find the
//! same surfaces bit for bit; what differs is the order in which a pixel's light is added (in
//! f64), which changes the 8-bit value only when it lies within 1e-15 of a rounding step. The
//! test allows 1 level on at most 0.1 % of the pixels' channels and nothing more.

mod common;

use sph::ExitStatus;
use std::path::Path;

use common::render::{sphere, sphere_scene};
use common::scene;
use sph::backend::BackendChoice;
use sph::comm::{threads, Communicator, Single};
use sph::decomp::Layout;
use sph::render::{self, psnr, Image};
use sph::run::{run, RunOptions};
use sph::scene::Scene;

const GOLDEN_DB: f64 = 40.0;

fn one_rank(scene: &Scene, particles: &[[f32; 3]]) -> Image {
    let settings = scene.render.clone().expect("a render node");
    render::render(scene, &settings, particles, &Single, None, None).expect("render").image.expect("rank 0's image")
}

fn reference(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/render").join(name)
}

fn golden(render: &str, name: &str) {
    let scene = sphere_scene(render);
    let image = one_rank(&scene, &sphere());
    let path = reference(name);
    if std::env::var_os("SPH_UPDATE_RENDER_REFERENCE").is_some() {
        image.write_png(&path, png::Compression::Best).expect("writing the reference");
    }
    let expected = Image::read_png(&path).expect("the committed reference (SPH_UPDATE_RENDER_REFERENCE=1 writes it)");
    let db = psnr(&expected, &image);
    assert!(db >= GOLDEN_DB, "{name}: PSNR {db:.1} dB < {GOLDEN_DB} dB against the reference");
    // The tolerance can fail: the iso-surface at 0.6 rho0 instead of 0.5 rho0 is below it.
    let moved = one_rank(&sphere_scene(&format!("threshold=600 {render}")), &sphere());
    let db = psnr(&expected, &moved);
    assert!(db < GOLDEN_DB, "{name}: a surface at 0.6 rho0 still scores {db:.1} dB: the tolerance cannot fail");
    let fluid = image.rgb.chunks(3).zip(expected.rgb.chunks(3)).filter(|(a, _)| a[2] > a[0] + 40).count();
    assert!(fluid > 500, "{name}: only {fluid} bluish pixels: is the fluid in view?");
}

#[test]
fn golden_images_of_a_sphere_of_fluid_in_a_tank() {
    let view = "size 160 120\ncamera fov=40 {\n eye 0.3 -0.3 0.34\n target 0.2 0.2 0.14\n}";
    golden(&format!("{{ {view} }}"), "sphere-raytrace.png");
    golden(&format!("mode=\"diffuse\" {{ {view} }}"), "sphere-diffuse.png");
}

/// The sphere rendered on `ranks` in-process ranks split by the scene's `decomposition`, against
/// one rank: the images and the rays handed over.
fn composite_matches_one_rank(render: &str, decomposition: &str, ranks: usize) -> u64 {
    let scene = scene_with_decomposition(render, decomposition);
    let particles = sphere();
    let single = one_rank(&scene, &particles);
    let counts: [Vec<(f32, u64)>; 3] = std::array::from_fn(|a| particles.iter().map(|p| (p[a], 1)).collect());
    let layout = Layout::new(&scene, ranks, &counts).expect("layout");
    let settings = scene.render.clone().expect("render node");
    let results = threads::run(ranks, |comm| {
        let mine: Vec<[f32; 3]> = particles.iter().filter(|p| layout.owner(**p) == comm.rank()).copied().collect();
        render::render(&scene, &settings, &mine, comm, Some(&layout), None).expect("render")
    });
    let forwarded = results.iter().map(|r| r.stats.forwarded).sum();
    for (rank, r) in results.iter().enumerate() {
        assert!(r.stats.segments > 0 && r.stats.particles > 0, "rank {rank} rendered nothing: {:?}", r.stats);
    }
    let composite = results.into_iter().next().and_then(|r| r.image).expect("rank 0 has the image");
    assert_eq!((composite.width, composite.height), (single.width, single.height));
    let diffs: Vec<u8> = composite.rgb.iter().zip(&single.rgb).map(|(a, b)| a.abs_diff(*b)).collect();
    let worst = diffs.iter().copied().max().unwrap_or(0);
    let differing = diffs.iter().filter(|&&d| d > 0).count();
    let what = format!("{render} on {ranks} ranks, {decomposition}");
    assert!(worst <= 1, "{what}: a channel differs by {worst} levels from one rank");
    assert!(differing * 1000 <= diffs.len(), "{what}: {differing} of {} channels differ", diffs.len());
    forwarded
}

fn scene_with_decomposition(render: &str, decomposition: &str) -> Scene {
    let mut scene = sphere_scene(render);
    scene.decomposition = common::scene(&format!(
        "fluid spacing=0.01\nblock {{\n min 0 0 0\n max 0.1 0.1 0.1\n}}\ntime steps=1\ndecomposition {decomposition}\n"
    ))
    .decomposition;
    scene
}

const LAYOUTS: [(&str, usize); 4] = [
    (r#""slab" axis="x""#, 2),
    (r#""slab" axis="z""#, 4),
    (r#""grid" { ranks 2 2 1 }"#, 4),
    (r#""grid" { ranks 2 1 2 }"#, 4),
];

#[test]
fn the_raytraced_composite_of_two_and_four_ranks_is_the_one_rank_image() {
    for (decomposition, ranks) in LAYOUTS {
        let forwarded = composite_matches_one_rank(r#"{ size 96 72 }"#, decomposition, ranks);
        assert!(forwarded > 0, "{decomposition} on {ranks} ranks: no ray crossed a cut");
    }
}

#[test]
fn the_diffuse_depth_composite_of_two_and_four_ranks_is_the_one_rank_image() {
    for (decomposition, ranks) in LAYOUTS {
        composite_matches_one_rank(r#"mode="diffuse" { size 96 72 }"#, decomposition, ranks);
    }
}

/// A small falling block for `sph run`: `extra` is appended to the scene.
fn run_scene(extra: &str) -> Scene {
    scene(&format!(
        r#"
        fluid spacing=0.02
        block {{
            min 0 0 0
            max 0.2 0.2 0.2
        }}
        boundary {{
            tank {{
                min 0 0 0
                max 0.4 0.2 0.4
                open "z+"
            }}
        }}
        effects {{
            gravity 0 0 -9.81
            pressure
        }}
        time steps=4 {{
            fixed dt=0.001
        }}
        {extra}
        "#
    ))
}

fn run_into(scene: &Scene, dir: &Path, ranks: usize) {
    let opts = RunOptions::new(BackendChoice::Cpu, dir.to_path_buf());
    threads::run(ranks, |comm| run(scene, &opts, comm).expect("run"));
}

fn images(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("run folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    names.sort();
    names
}

#[test]
fn a_scene_without_render_writes_no_image() {
    let dir = tempfile::tempdir().expect("temp dir");
    run_into(&run_scene("output interval=0.002"), dir.path(), 1);
    assert!(dir.path().join("frame_00000.vtu").exists(), "the run wrote its frames");
    assert_eq!(images(dir.path()), Vec::<String>::new());
}

#[test]
fn a_scene_with_render_writes_images_during_the_run_on_one_and_two_ranks() {
    for ranks in [1, 2] {
        let dir = tempfile::tempdir().expect("temp dir");
        run_into(&run_scene("output interval=0.002\nrender mode=\"diffuse\" {\n size 48 32\n}"), dir.path(), ranks);
        assert_eq!(images(dir.path()), ["render_00000.png", "render_00001.png", "render_00002.png"], "{ranks} ranks");
        let image = Image::read_png(&dir.path().join("render_00002.png")).expect("a PNG");
        assert_eq!((image.width, image.height), (48, 32));
    }
}

#[test]
fn sph_render_replays_the_frames_of_one_and_two_rank_runs() {
    let scene = run_scene("output interval=0.002");
    let mut one = None;
    for ranks in [1, 2] {
        let dir = tempfile::tempdir().expect("temp dir");
        run_into(&scene, dir.path(), ranks);
        let with_render = run_scene("output interval=0.002\nrender mode=\"diffuse\" {\n size 40 30\n}");
        let out = dir.path().join("render");
        let done = render::replay::replay(&with_render, dir.path(), &out, 10.0, BackendChoice::Cpu).expect("replay");
        assert_eq!(done.frames, 3);
        assert_eq!(images(&out), ["animation.png", "render_00000.png", "render_00001.png", "render_00002.png"]);
        let last = Image::read_png(&out.join("render_00002.png")).expect("a PNG");
        // The frames of two ranks are the same particles: the same image.
        match &one {
            None => one = Some(last),
            Some(first) => assert!(psnr(first, &last) > 40.0, "two-rank frames render otherwise"),
        }
    }
}

#[test]
fn replay_says_what_is_missing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let e = render::replay::frames(dir.path()).expect_err("no frames.pvd");
    assert!(e.to_string().contains("frames.pvd") && e.exit_code() == 2, "{e}");
    let e = render::replay::scene_file(dir.path()).expect_err("no summary.json");
    assert!(e.to_string().contains("summary.json"), "{e}");
}

#[test]
fn sph_render_on_a_folder_without_a_run_exits_2_and_says_why() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out =
        std::process::Command::new(env!("CARGO_BIN_EXE_sph")).arg("render").arg(dir.path()).output().expect("sph");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("summary.json") && stderr.contains("sph run"), "{stderr}");
}
