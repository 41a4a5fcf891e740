//! Every kernel variant compiles with NVRTC to CUBIN for sm_90, and the structs shared with the
//! kernels have the Rust layout. Needs only libnvrtc (no GPU): CI gets it from the pip wheel
//! `nvidia-cuda-nvrtc==13.0.88` (see docs/cuda.md). Without NVRTC the tests are reported as
//! ignored, with the reason, unless `SPH_REQUIRE_NVRTC` is set (CI sets it), so CI cannot skip
//! them silently.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rayon::prelude::*;
use sph::backend::cuda::config::{Headers, Specialisation, Variant};
use sph::backend::cuda::kernels::{KernelFile, COMMON_HEADER};
use sph::backend::cuda::{nvrtc, params, twins};

/// The architecture CI compiles for (the H100 machines).
const ARCH: i32 = 90;

fn every_kernel_variant_compiles_to_cubin_for_sm_90() {
    let version = nvrtc::version().expect("NVRTC version");
    let archs = nvrtc::supported_archs().expect("NVRTC architectures");
    assert!(archs.contains(&ARCH), "NVRTC {version:?} cannot compile for sm_{ARCH}: {archs:?}");

    // Each file depends only on its groups of defines: compile each distinct header once.
    let variants = Variant::all();
    let mut jobs: BTreeMap<(KernelFile, Headers), Variant> = BTreeMap::new();
    for &v in &variants {
        let spec = Specialisation::example(v);
        for file in KernelFile::ALL {
            jobs.entry((file, spec.headers(file.groups()))).or_insert(v);
        }
    }
    let done = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    let sizes = Mutex::new(BTreeMap::<&str, (usize, usize)>::new());
    jobs.par_iter().for_each(|((file, _), v)| {
        match nvrtc::compile_file(*file, &Specialisation::example(*v), ARCH) {
            Ok(cubin) => {
                assert!(cubin.len() > 4 && &cubin[..4] == b"\x7fELF", "{} {v:?}: not an ELF CUBIN", file.file_name());
                let mut s = sizes.lock().unwrap();
                let e = s.entry(file.file_name()).or_insert((0, 0));
                e.0 += 1;
                e.1 = e.1.max(cubin.len());
            }
            Err(e) => failures.lock().unwrap().push(format!("{v:?}: {e}")),
        }
        done.fetch_add(1, Ordering::Relaxed);
    });
    for (file, (count, max)) in sizes.lock().unwrap().iter() {
        println!("{file}: {count} variants compiled (largest CUBIN {max} bytes)");
    }
    let failures = failures.into_inner().unwrap();
    assert!(failures.is_empty(), "{} of {} compiles failed:\n{}", failures.len(), jobs.len(), failures.join("\n\n"));
    println!("{} compiles for {} variants with NVRTC {}.{}", done.into_inner(), variants.len(), version.0, version.1);
}

/// kernels/twins.cu (the device functions evaluated one by one, run only on a GPU by
/// tests/cuda_parity.rs) compiles for every physics combination of the twin test's slots: each
/// distinct pair of generated headers once.
fn the_twin_kernel_compiles_for_every_physics_combination() {
    let mut headers = std::collections::BTreeSet::new();
    for v in Variant::all() {
        headers.insert(Specialisation::example(v).headers(&twins::groups()));
    }
    let failures: Vec<String> = headers
        .par_iter()
        .filter_map(|generated| {
            nvrtc::compile_source(
                "twins.cu",
                twins::SOURCE,
                &nvrtc::program_headers(COMMON_HEADER, generated),
                &nvrtc::options(ARCH),
            )
            .err()
            .map(|e| e.to_string())
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} twin compiles failed:\n{}",
        failures.len(),
        headers.len(),
        failures.join("\n\n")
    );
    println!("twins.cu: {} physics combinations compiled", headers.len());
}

fn the_cuda_structs_have_the_rust_layout() {
    let generated = Specialisation::example(Variant::all()[0]).headers(&[]);
    let src = params::layout_check_source();
    nvrtc::compile_source(
        "layout_check.cu",
        &src,
        &nvrtc::program_headers(COMMON_HEADER, &generated),
        &nvrtc::options(ARCH),
    )
    .unwrap_or_else(|e| panic!("the CUDA mirror of the parameter structs differs from Rust:\n{e}"));
}

fn the_layout_check_catches_a_wrong_layout() {
    let generated = Specialisation::example(Variant::all()[0]).headers(&[]);
    let size = params::StepParams::layout().size;
    let wrong = params::layout_check_source()
        .replace(&format!("sizeof(StepParams) == {size}"), &format!("sizeof(StepParams) == {}", size + 4));
    assert_ne!(wrong, params::layout_check_source(), "the test's excerpt of the size check is out of date");
    let err = nvrtc::compile_source(
        "layout_check.cu",
        &wrong,
        &nvrtc::program_headers(COMMON_HEADER, &generated),
        &nvrtc::options(ARCH),
    )
    .expect_err("a wrong size must fail to compile");
    let text = err.to_string();
    assert!(text.contains("layout_check.cu") && text.contains("sizeof(StepParams)"), "{text}");
}

fn the_layout_check_catches_swapped_fields() {
    let generated = Specialisation::example(Variant::all()[0]).headers(&[]);
    let original =
        "    float dt;                         // time step [s]\n    float half_dt;                    // dt / 2 [s]\n";
    assert!(COMMON_HEADER.contains(original), "the test's excerpt of StepParams is out of date");
    let swapped = COMMON_HEADER.replace(
        original,
        "    float half_dt;                    // dt / 2 [s]\n    float dt;                         // time step [s]\n",
    );
    let err = nvrtc::compile_source(
        "layout_check.cu",
        &params::layout_check_source(),
        &nvrtc::program_headers(&swapped, &generated),
        &nvrtc::options(ARCH),
    )
    .expect_err("swapped fields must fail the check");
    assert!(err.to_string().contains("StepParams::dt is not at bytes 40..=43"), "{err}");
}

fn a_compile_error_reports_the_file_and_the_nvrtc_log() {
    let err = nvrtc::compile_source(
        "broken.cu",
        "extern \"C\" __global__ void k() { undeclared(); }",
        &[],
        &nvrtc::options(ARCH),
    )
    .expect_err("must not compile");
    let text = err.to_string();
    assert!(text.contains("kernels/broken.cu") && text.contains("undeclared"), "{text}");
}

/// Every test needs NVRTC: without it they are reported as ignored (libtest-mimic: the standard
/// harness cannot decide that at run time), unless `SPH_REQUIRE_NVRTC` is set (CI sets it), which
/// makes a missing NVRTC a failure.
fn main() {
    let tests: &[(&str, fn())] = &[
        ("every_kernel_variant_compiles_to_cubin_for_sm_90", every_kernel_variant_compiles_to_cubin_for_sm_90),
        (
            "the_twin_kernel_compiles_for_every_physics_combination",
            the_twin_kernel_compiles_for_every_physics_combination,
        ),
        ("the_cuda_structs_have_the_rust_layout", the_cuda_structs_have_the_rust_layout),
        ("the_layout_check_catches_a_wrong_layout", the_layout_check_catches_a_wrong_layout),
        ("the_layout_check_catches_swapped_fields", the_layout_check_catches_swapped_fields),
        ("a_compile_error_reports_the_file_and_the_nvrtc_log", a_compile_error_reports_the_file_and_the_nvrtc_log),
    ];
    let args = libtest_mimic::Arguments::from_args();
    let missing = !nvrtc::available();
    if missing {
        if std::env::var_os("SPH_REQUIRE_NVRTC").is_some() {
            panic!("SPH_REQUIRE_NVRTC is set but libnvrtc cannot be loaded (LD_LIBRARY_PATH?)");
        }
        eprintln!("kernels_compile: ignored: NVRTC not found; set SPH_REQUIRE_NVRTC=1 to make this a failure");
    }
    let trials = tests
        .iter()
        .map(|&(name, test)| {
            libtest_mimic::Trial::test(name, move || {
                test();
                Ok(())
            })
            .with_ignored_flag(missing)
        })
        .collect();
    libtest_mimic::run(&args, trials).exit();
}
