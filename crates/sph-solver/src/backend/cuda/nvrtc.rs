//! Run-time compilation with NVRTC to CUBIN for the device's architecture, and the module cache.
//!
//! Every kernel file is one NVRTC program named after the file, with in-memory headers:
//! kernels/common.cuh, the generated `sph_config.cuh` and `sph_effects.cuh` of the scene's
//! specialisation, and the generated `sph_args.cuh` of the kernels' arguments. Options:
//! `--gpu-architecture=sm_XX -lineinfo --std=c++17 --fmad=false` (no contraction of a * b + c, so
//! the arithmetic rounds like the Rust reference). The CUBIN comes from `nvrtcGetCUBIN` (never PTX:
//! a newer NVRTC's PTX may be rejected by an older driver).
//!
//! Compiled CUBINs are cached in memory (per process) and on disk in `$XDG_CACHE_HOME/sph/` or
//! `~/.cache/sph/`, keyed by a 128-bit FNV-1a hash of the sources, the generated headers, the
//! options, the architecture and the NVRTC version. A failed compile returns the NVRTC log with
//! the file name.

use std::collections::HashMap;
use std::ffi::{c_char, CStr, CString};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

use cudarc::nvrtc::sys;

use super::args;
use super::config::{Headers, Specialisation};
use super::kernels::{Unit, COMMON_HEADER};
use super::CudaError;

/// Whether libnvrtc can be loaded (cudarc panics on first use when it cannot).
pub fn available() -> bool {
    // SAFETY: only tries to dlopen the library; no NVRTC function is called.
    unsafe { sys::is_culib_present() }
}

fn require() -> Result<(), CudaError> {
    if available() {
        Ok(())
    } else {
        Err(CudaError::NoNvrtc)
    }
}

fn check(what: &'static str, result: sys::nvrtcResult) -> Result<(), CudaError> {
    match result {
        sys::nvrtcResult::NVRTC_SUCCESS => Ok(()),
        code => Err(CudaError::Nvrtc { what, code: format!("{code:?}") }),
    }
}

/// The NVRTC version (major, minor).
pub fn version() -> Result<(i32, i32), CudaError> {
    require()?;
    let (mut major, mut minor) = (0, 0);
    // SAFETY: two valid out-pointers; the library is present (checked above).
    check("nvrtcVersion", unsafe { sys::nvrtcVersion(&mut major, &mut minor) })?;
    Ok((major, minor))
}

/// The real architectures (e.g. 90 for sm_90) NVRTC can compile for.
pub fn supported_archs() -> Result<Vec<i32>, CudaError> {
    require()?;
    let mut n = 0;
    // SAFETY: valid out-pointer; library present.
    check("nvrtcGetNumSupportedArchs", unsafe { sys::nvrtcGetNumSupportedArchs(&mut n) })?;
    let mut archs = vec![0; n.max(0) as usize];
    // SAFETY: `archs` holds exactly the number of entries NVRTC reported.
    check("nvrtcGetSupportedArchs", unsafe { sys::nvrtcGetSupportedArchs(archs.as_mut_ptr()) })?;
    Ok(archs)
}

/// The architecture to compile for on a device of compute capability (major, minor): the device's
/// own when NVRTC supports it, else the newest supported one of the same major version (CUBINs run
/// on later minor versions).
pub fn arch_for(major: i32, minor: i32) -> Result<i32, CudaError> {
    let want = 10 * major + minor;
    let archs = supported_archs()?;
    if archs.contains(&want) {
        return Ok(want);
    }
    archs.iter().copied().filter(|&a| a / 10 == major && a <= want).max().ok_or(CudaError::UnsupportedArch {
        major,
        minor,
        supported: archs,
    })
}

/// The NVRTC options for `arch` (e.g. 90).
pub fn options(arch: i32) -> Vec<String> {
    vec![format!("--gpu-architecture=sm_{arch}"), "-lineinfo".into(), "--std=c++17".into(), "--fmad=false".into()]
}

/// An NVRTC program, destroyed on drop.
struct Program(sys::nvrtcProgram);

impl Drop for Program {
    fn drop(&mut self) {
        // SAFETY: the handle came from nvrtcCreateProgram and is destroyed once; the result of a
        // destroy is not actionable.
        unsafe {
            sys::nvrtcDestroyProgram(&mut self.0);
        }
    }
}

/// Compiles one translation unit to CUBIN. `name` is the program name shown in the log;
/// `headers` are (include name, text) pairs.
pub fn compile_source(
    name: &str,
    source: &str,
    headers: &[(&str, &str)],
    options: &[String],
) -> Result<Vec<u8>, CudaError> {
    require()?;
    let c = |s: &str| {
        CString::new(s).map_err(|_| CudaError::Nvrtc { what: "a NUL byte in a kernel source", code: name.into() })
    };
    let src = c(source)?;
    let prog_name = c(name)?;
    let header_texts = headers.iter().map(|(_, t)| c(t)).collect::<Result<Vec<_>, _>>()?;
    let header_names = headers.iter().map(|(n, _)| c(n)).collect::<Result<Vec<_>, _>>()?;
    let text_ptrs: Vec<*const c_char> = header_texts.iter().map(|s| s.as_ptr()).collect();
    let name_ptrs: Vec<*const c_char> = header_names.iter().map(|s| s.as_ptr()).collect();
    let opts = options.iter().map(|o| c(o)).collect::<Result<Vec<_>, _>>()?;
    let opt_ptrs: Vec<*const c_char> = opts.iter().map(|s| s.as_ptr()).collect();

    let mut raw = std::ptr::null_mut();
    // SAFETY: every pointer refers to a NUL-terminated string that outlives the program; the
    // header arrays have `headers.len()` entries each.
    check("nvrtcCreateProgram", unsafe {
        sys::nvrtcCreateProgram(
            &mut raw,
            src.as_ptr(),
            prog_name.as_ptr(),
            headers.len() as i32,
            text_ptrs.as_ptr(),
            name_ptrs.as_ptr(),
        )
    })?;
    let prog = Program(raw);
    // SAFETY: valid program; `opt_ptrs` has `opts.len()` NUL-terminated strings.
    let compiled = unsafe { sys::nvrtcCompileProgram(prog.0, opt_ptrs.len() as i32, opt_ptrs.as_ptr()) };
    if compiled != sys::nvrtcResult::NVRTC_SUCCESS {
        return Err(CudaError::Compile { file: name.to_string(), options: options.join(" "), log: log(&prog) });
    }
    let mut size = 0usize;
    // SAFETY: valid, compiled program; valid out-pointer.
    check("nvrtcGetCUBINSize", unsafe { sys::nvrtcGetCUBINSize(prog.0, &mut size) })?;
    let mut cubin = vec![0u8; size];
    // SAFETY: `cubin` has the size NVRTC reported.
    check("nvrtcGetCUBIN", unsafe { sys::nvrtcGetCUBIN(prog.0, cubin.as_mut_ptr() as *mut c_char) })?;
    Ok(cubin)
}

fn log(prog: &Program) -> String {
    let mut size = 0usize;
    // SAFETY: valid program; valid out-pointer.
    if unsafe { sys::nvrtcGetProgramLogSize(prog.0, &mut size) } != sys::nvrtcResult::NVRTC_SUCCESS || size == 0 {
        return String::from("(no log)");
    }
    let mut buf = vec![0u8; size];
    // SAFETY: `buf` has the size NVRTC reported, NUL included.
    if unsafe { sys::nvrtcGetProgramLog(prog.0, buf.as_mut_ptr() as *mut c_char) } != sys::nvrtcResult::NVRTC_SUCCESS {
        return String::from("(no log)");
    }
    CStr::from_bytes_until_nul(&buf).map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Compiles one kernel file for a specialisation (no cache).
pub fn compile_file(file: impl Into<Unit>, spec: &Specialisation, arch: i32) -> Result<Vec<u8>, CudaError> {
    let unit = file.into();
    let generated = spec.headers(unit.groups);
    compile_source(unit.name, unit.source, &program_headers(COMMON_HEADER, &generated), &options(arch))
}

/// The headers a kernel file is compiled with: `common` as kernels/common.cuh, the two generated
/// ones of the specialisation (`Specialisation::headers`) and the kernels' arguments
/// (`args::header`).
pub fn program_headers<'a>(common: &'a str, generated: &'a Headers) -> [(&'a str, &'a str); 4] {
    [
        ("common.cuh", common),
        (generated[0].0, &generated[0].1),
        (generated[1].0, &generated[1].1),
        (args::HEADER, args::header()),
    ]
}

/// 128-bit FNV-1a.
fn fnv1a128(parts: &[&[u8]]) -> u128 {
    const OFFSET: u128 = 0x6c62272e07bb014262b821756295c58d;
    const PRIME: u128 = 0x0000000001000000000000000000013B;
    let mut h = OFFSET;
    for part in parts {
        for &b in part.iter() {
            h ^= b as u128;
            h = h.wrapping_mul(PRIME);
        }
        for &b in &(part.len() as u64).to_le_bytes() {
            h ^= b as u128;
            h = h.wrapping_mul(PRIME);
        }
    }
    h
}

/// The cache folder: `$XDG_CACHE_HOME/sph` or `~/.cache/sph` (None when neither is set).
pub fn cache_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").filter(|v| !v.is_empty()).map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("sph"))
}

fn memory_cache() -> &'static Mutex<HashMap<u128, Arc<Vec<u8>>>> {
    static CACHE: OnceLock<Mutex<HashMap<u128, Arc<Vec<u8>>>>> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The cache key of one kernel file for a specialisation, architecture and NVRTC version.
pub fn cache_key(file: impl Into<Unit>, spec: &Specialisation, arch: i32, nvrtc: (i32, i32)) -> u128 {
    let unit = file.into();
    let [(_, config), (_, effects)] = spec.headers(unit.groups);
    let opts = options(arch).join(" ");
    let version = format!("nvrtc {}.{} sm_{arch}", nvrtc.0, nvrtc.1);
    fnv1a128(&[
        b"sph cuda module v2",
        unit.name.as_bytes(),
        unit.source.as_bytes(),
        COMMON_HEADER.as_bytes(),
        args::header().as_bytes(),
        config.as_bytes(),
        effects.as_bytes(),
        opts.as_bytes(),
        version.as_bytes(),
    ])
}

/// Where a CUBIN came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    Memory,
    Disk,
    Compiled,
}

/// The CUBIN of one kernel file: from the memory cache, the disk cache, or NVRTC (then cached).
/// `fresh` bypasses both caches for reading (a cached CUBIN the driver rejected).
pub fn cubin(
    file: impl Into<Unit>,
    spec: &Specialisation,
    arch: i32,
    fresh: bool,
) -> Result<(Arc<Vec<u8>>, Origin), CudaError> {
    let file = file.into();
    let key = cache_key(file, spec, arch, version()?);
    if !fresh {
        if let Some(c) = memory_cache().lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok((c, Origin::Memory));
        }
    }
    let path = cache_dir().map(|d| d.join(format!("{key:032x}.cubin")));
    if !fresh {
        if let Some(bytes) = path.as_ref().and_then(|p| std::fs::read(p).ok()).filter(|b| !b.is_empty()) {
            let c = Arc::new(bytes);
            if let Ok(mut m) = memory_cache().lock() {
                m.insert(key, c.clone());
            }
            return Ok((c, Origin::Disk));
        }
    }
    let c = Arc::new(compile_file(file, spec, arch)?);
    if let Some(path) = path {
        store(&path, &c);
    }
    if let Ok(mut m) = memory_cache().lock() {
        m.insert(key, c.clone());
    }
    Ok((c, Origin::Compiled))
}

/// Loads the module of `file` for `spec` on `ctx`: the CUBIN from the caches or NVRTC, compiled
/// afresh when the driver rejects a cached one.
pub fn load_module(
    ctx: &Arc<cudarc::driver::CudaContext>,
    file: impl Into<Unit>,
    spec: &Specialisation,
    arch: i32,
) -> Result<Arc<cudarc::driver::CudaModule>, CudaError> {
    let file = file.into();
    let failed = |source| CudaError::Driver { what: format!("loading the module of kernels/{}", file.name), source };
    let (cubin, origin) = cubin(file, spec, arch, false)?;
    match ctx.load_module(cudarc::nvrtc::Ptx::from_binary(cubin.to_vec())) {
        Ok(m) => Ok(m),
        Err(_) if origin != Origin::Compiled => {
            let (fresh, _) = self::cubin(file, spec, arch, true)?;
            ctx.load_module(cudarc::nvrtc::Ptx::from_binary(fresh.to_vec())).map_err(failed)
        }
        Err(e) => Err(failed(e)),
    }
}

/// Writes a cache entry atomically (temporary file, then rename); a cache that cannot be written
/// only costs a recompilation next time.
fn store(path: &std::path::Path, bytes: &[u8]) {
    let Some(dir) = path.parent() else { return };
    if std::fs::create_dir_all(dir).is_err() {
        return;
    }
    let _ = crate::io::atomic::write(path, bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_separates_parts() {
        assert_ne!(fnv1a128(&[b"ab", b"c"]), fnv1a128(&[b"a", b"bc"]));
        assert_ne!(fnv1a128(&[b""]), fnv1a128(&[]));
    }

    #[test]
    fn options_name_the_architecture() {
        assert_eq!(options(90)[0], "--gpu-architecture=sm_90");
        assert!(options(90).iter().any(|o| o == "--fmad=false"));
    }
}
