//! Per-scene specialisation of the kernels: the enabled effects and every physical constant of a
//! scene become `#define`s of a generated header, `sph_config.cuh`, so that NVRTC compiles only
//! what the scene simulates (an absent effect is not in the machine code) with its constants
//! folded in.
//!
//! The constants are the f32 values the CPU backend uses, computed here with the same expressions
//! as the constructors in `crate::physics` (where those fields are private) or taken from the
//! public constructors themselves; they are printed in the shortest form that parses back to the
//! same bits.
//!
//! Each kernel file sees only the groups of defines it reads (`KernelFile::groups`), so a file is
//! recompiled only when something it depends on changes, and `Variant::all` enumerates every
//! structural combination for the compile test.

use std::f32::consts::PI;
use std::fmt::Write as _;

use crate::physics::eos::Tait;
use crate::physics::viscosity::Artificial;
use crate::scene::{EquationOfState, KernelKind, PressureForm, Scene, Viscosity};

/// Threads per block of every particle kernel (CUDA twin: `SPH_BLOCK`).
pub const BLOCK: u32 = 256;

/// A group of defines; each kernel file declares the groups it reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    /// Block hashing: support radius, cell size and span, periodicity.
    Hash,
    /// The smoothing kernel family and its constants.
    Kernel,
    /// Fluid particle mass and rest density.
    Material,
    /// Whether boundary particles exist.
    Boundary,
    /// The equation of state.
    Pressure,
    /// The pressure-force formulation (only the force pass reads it).
    PressureForce,
    /// The viscosity model and wall friction.
    Viscosity,
    /// The body force.
    Gravity,
    /// The step guard bounds.
    Guard,
}

/// Smoothing kernel constants (CUDA twins: `SPH_KERNEL_*` in kernels/common.cuh).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KernelSpec {
    /// Rust twin: `physics::kernels::Muller2003`.
    Muller2003 { h: f32, h2: f32, poly6: f32, spiky: f32, r_min: f32 },
    /// Rust twin: `physics::kernels::CubicSpline`.
    CubicSpline { inv_h: f32, sigma: f32 },
    /// Rust twin: `physics::kernels::WendlandC2`.
    WendlandC2 { inv_hs: f32, sigma: f32, grad: f32 },
}

impl KernelSpec {
    /// The constants of `kind` for support radius `support`, computed with the expressions of
    /// the `new` functions in `physics::kernels`.
    pub fn new(kind: KernelKind, support: f32) -> Self {
        match kind {
            KernelKind::Muller2003 => {
                let h = support;
                KernelSpec::Muller2003 {
                    h,
                    h2: h * h,
                    poly6: 315.0 / (64.0 * PI * h.powi(9)),
                    spiky: -45.0 / (PI * h.powi(6)),
                    r_min: 1e-12 * h,
                }
            }
            KernelKind::CubicSpline => {
                KernelSpec::CubicSpline { inv_h: 1.0 / support, sigma: 8.0 / (PI * support.powi(3)) }
            }
            KernelKind::WendlandC2 => {
                let hs = 0.5 * support;
                KernelSpec::WendlandC2 {
                    inv_hs: 1.0 / hs,
                    sigma: 21.0 / (16.0 * PI * hs.powi(3)),
                    grad: -105.0 / (16.0 * PI * hs.powi(5)),
                }
            }
        }
    }

    /// W(r2) with these constants; the host twin of `kernel_w`, used to check the constants
    /// against `physics::kernels` bit for bit.
    pub fn w(&self, r2: f32) -> f32 {
        match *self {
            KernelSpec::Muller2003 { h2, poly6, .. } => {
                let d = (h2 - r2).max(0.0);
                poly6 * d * d * d
            }
            KernelSpec::CubicSpline { inv_h, sigma } => {
                let q = r2.sqrt() * inv_h;
                if q <= 0.5 {
                    sigma * (6.0 * q * q * (q - 1.0) + 1.0)
                } else if q < 1.0 {
                    let d = 1.0 - q;
                    sigma * 2.0 * d * d * d
                } else {
                    0.0
                }
            }
            KernelSpec::WendlandC2 { inv_hs, sigma, .. } => {
                let q = r2.sqrt() * inv_hs;
                let d = (1.0 - 0.5 * q).max(0.0);
                let d2 = d * d;
                sigma * d2 * d2 * (2.0 * q + 1.0)
            }
        }
    }

    /// grad W factor with these constants (host twin of `kernel_grad_factor`).
    pub fn grad_factor(&self, r2: f32) -> f32 {
        match *self {
            KernelSpec::Muller2003 { h, spiky, r_min, .. } => {
                let r = r2.sqrt();
                let d = (h - r).max(0.0);
                spiky * d * d / r.max(r_min)
            }
            KernelSpec::CubicSpline { inv_h, sigma } => {
                let r = r2.sqrt();
                let q = r * inv_h;
                let s = sigma * inv_h;
                if q <= 0.5 {
                    s * inv_h * (18.0 * q - 12.0)
                } else if q < 1.0 {
                    let d = 1.0 - q;
                    -6.0 * s * d * d / r
                } else {
                    0.0
                }
            }
            KernelSpec::WendlandC2 { inv_hs, grad, .. } => {
                let q = r2.sqrt() * inv_hs;
                let d = (1.0 - 0.5 * q).max(0.0);
                grad * d * d * d
            }
        }
    }
}

/// Equation-of-state constants (CUDA twin: `eos_pressure`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EosSpec {
    /// Rust twin: `physics::eos::Linear`.
    Linear { stiffness: f32 },
    /// Rust twin: `physics::eos::Tait` (its public fields).
    Tait { b: f32, gamma: f32, inv_rest_density: f32 },
}

/// Viscosity constants (CUDA twin: `viscosity_accel`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViscositySpec {
    /// Rust twin: `physics::viscosity::Muller2003` with its `ViscosityLaplacian`.
    Muller2003 { mu: f32, lap_h: f32, lap_c: f32 },
    /// Rust twin: `physics::viscosity::Artificial`.
    Artificial { alpha_c_h: f32, eps_h2: f32 },
}

/// The kernel radius, in initial spacings, from which the default cells are half a kernel radius.
/// Measured on an H100 at 4M particles (reports/cell-size), time per step with cells of r/1, r/2,
/// r/3: r = 1.74 s 3.49, 4.18, 7.85 ms; 2.0 s 3.94, 3.65, 7.93 ms; 2.6 s 8.24, 6.13, 9.99 ms;
/// 3.5 s 16.2, 10.9, 12.0 ms. Half-radius cells win from 2.0 s on and lose at 1.74 s (cells of
/// 0.87 s hold less than a particle: the cell bounds read cost more than the candidates skipped);
/// the threshold is placed between the two. Thirds never won up to 3.5 s.
pub const HALF_RADIUS_CELLS_FROM: f64 = 1.87;

/// The cell span (cells per kernel radius) when the scene does not say: 2 from a kernel radius of
/// `HALF_RADIUS_CELLS_FROM` spacings, else 1.
pub fn default_cell_span(kernel_radius: f64, spacing: f64) -> u32 {
    if kernel_radius >= HALF_RADIUS_CELLS_FROM * spacing {
        2
    } else {
        1
    }
}

/// The cell spans a scene can ask for, so the ones the compile test builds.
pub const CELL_SPANS: std::ops::RangeInclusive<u32> = 1..=crate::scene::schema::MAX_CELLS_PER_RADIUS as u32;

/// Everything the kernels of one scene are compiled with.
#[derive(Debug, Clone, PartialEq)]
pub struct Specialisation {
    pub kernel_kind: KernelKind,
    pub kernel: KernelSpec,
    /// Support radius H \[m\].
    pub support: f32,
    /// Cells per support radius: the GPU's cells are `support / cell_span` wide.
    pub cell_span: u32,
    pub eos: Option<EosSpec>,
    pub clamp_negative: bool,
    /// The pressure-force formulation (meaningful with an equation of state).
    pub pressure_form: PressureForm,
    pub viscosity: Option<ViscositySpec>,
    pub gravity: Option<[f32; 3]>,
    /// Some axis is periodic (the periods themselves are in `StepParams`).
    pub periodic: bool,
    /// The scene has boundary particles.
    pub boundary: bool,
    /// Fluid particle mass \[kg\].
    pub mass: f32,
    /// Rest density \[kg/m^3\].
    pub rest_density: f32,
    pub wall_friction: f32,
    /// Guard: largest density \[kg/m^3\].
    pub max_density: f32,
    /// Guard: largest squared speed \[m^2/s^2\].
    pub max_speed2: f32,
}

impl Specialisation {
    /// The specialisation of a scene (mirrors `physics::dispatch` and `CpuSolver::new`).
    pub fn from_scene(scene: &Scene, has_boundary: bool) -> Self {
        let support = scene.fluid.kernel_radius as f32;
        let rest_density = scene.fluid.rest_density as f32;
        let (eos, clamp_negative, pressure_form) = match &scene.effects.pressure {
            None => (None, false, PressureForm::Monaghan1992),
            Some(p) => {
                let eos = match p.eos {
                    EquationOfState::Linear { stiffness } => EosSpec::Linear { stiffness: stiffness as f32 },
                    EquationOfState::Tait { gamma, sound_speed } => {
                        let t = Tait::new(rest_density, sound_speed as f32, gamma as f32, p.clamp_negative);
                        EosSpec::Tait { b: t.b, gamma: t.gamma, inv_rest_density: t.inv_rest_density }
                    }
                };
                (Some(eos), p.clamp_negative, p.form)
            }
        };
        let viscosity = match scene.effects.viscosity {
            None => None,
            Some(Viscosity::Muller2003 { mu }) => {
                Some(ViscositySpec::Muller2003 { mu: mu as f32, lap_h: support, lap_c: 45.0 / (PI * support.powi(6)) })
            }
            Some(Viscosity::Artificial { alpha }) => {
                let a = Artificial::new(alpha as f32, scene.sound_speed() as f32, support);
                Some(ViscositySpec::Artificial { alpha_c_h: a.alpha_c_h, eps_h2: a.eps_h2 })
            }
        };
        Self {
            kernel_kind: scene.kernel,
            kernel: KernelSpec::new(scene.kernel, support),
            support,
            cell_span: scene
                .search
                .cells_per_radius
                .unwrap_or_else(|| default_cell_span(scene.fluid.kernel_radius, scene.fluid.spacing)),
            eos,
            clamp_negative,
            pressure_form,
            viscosity,
            gravity: scene.effects.gravity.map(|g| g.map(|c| c as f32)),
            periodic: scene.boundary.tank.is_some() && scene.boundary.periodic.iter().any(|&p| p),
            boundary: has_boundary,
            mass: scene.fluid.mass as f32,
            rest_density,
            wall_friction: scene.boundary.wall_friction as f32,
            max_density: (scene.guard.max_density_ratio * scene.fluid.rest_density) as f32,
            max_speed2: (scene.guard.max_speed * scene.guard.max_speed) as f32,
        }
    }

    /// A specialisation with the structure of `variant` and plausible constants (the seed's
    /// water at 1 cm spacing), for compiling every variant.
    pub fn example(variant: Variant) -> Self {
        let support = 0.0174f32;
        let rest_density = 1000.0f32;
        let eos = match variant.eos {
            EosChoice::None => None,
            EosChoice::Linear { .. } => Some(EosSpec::Linear { stiffness: 2.0 }),
            EosChoice::Tait { clamp, .. } => {
                let t = Tait::new(rest_density, 20.0, 7.0, clamp);
                Some(EosSpec::Tait { b: t.b, gamma: t.gamma, inv_rest_density: t.inv_rest_density })
            }
        };
        let viscosity = match variant.viscosity {
            ViscosityChoice::None => None,
            ViscosityChoice::Muller2003 => {
                Some(ViscositySpec::Muller2003 { mu: 0.35, lap_h: support, lap_c: 45.0 / (PI * support.powi(6)) })
            }
            ViscosityChoice::Artificial => {
                let a = Artificial::new(0.05, 20.0, support);
                Some(ViscositySpec::Artificial { alpha_c_h: a.alpha_c_h, eps_h2: a.eps_h2 })
            }
        };
        Self {
            kernel_kind: variant.kernel,
            kernel: KernelSpec::new(variant.kernel, support),
            support,
            cell_span: variant.cell_span,
            eos,
            clamp_negative: variant.eos.clamp(),
            pressure_form: variant.eos.form(),
            viscosity,
            gravity: variant.gravity.then_some([0.0, 0.0, -9.81]),
            periodic: variant.periodic,
            boundary: variant.boundary,
            mass: 1.3717421e-3,
            rest_density,
            wall_friction: 1.0,
            max_density: 2000.0,
            max_speed2: 2500.0,
        }
    }

    /// The structural choices of this specialisation.
    pub fn variant(&self) -> Variant {
        Variant {
            kernel: self.kernel_kind,
            eos: match self.eos {
                None => EosChoice::None,
                Some(EosSpec::Linear { .. }) => {
                    EosChoice::Linear { clamp: self.clamp_negative, form: self.pressure_form }
                }
                Some(EosSpec::Tait { .. }) => EosChoice::Tait { clamp: self.clamp_negative, form: self.pressure_form },
            },
            viscosity: match self.viscosity {
                None => ViscosityChoice::None,
                Some(ViscositySpec::Muller2003 { .. }) => ViscosityChoice::Muller2003,
                Some(ViscositySpec::Artificial { .. }) => ViscosityChoice::Artificial,
            },
            gravity: self.gravity.is_some(),
            periodic: self.periodic,
            boundary: self.boundary,
            cell_span: self.cell_span,
        }
    }

    /// The edge of the GPU's cells \[m\] (CUDA twin: `SPH_CELL`).
    pub fn cell_size(&self) -> f32 {
        self.support / self.cell_span as f32
    }

    /// The squared radius the cell walk prunes with \[m^2\]: the support plus 1/32 cell, so that
    /// the rounding of a position in cell units (under 2^-7 cells below 2^16 cells from the
    /// origin) never prunes a cell that holds a neighbour (CUDA twin: `SPH_SEARCH2`).
    pub fn search_radius2(&self) -> f32 {
        let r = super::grid::search_radius(self.support, self.cell_size());
        r * r
    }

    /// The text of `sph_config.cuh` for a kernel file that reads `groups`.
    pub fn header(&self, groups: &[Group]) -> String {
        let mut h = Header(String::new());
        h.0.push_str(
            "// Generated by src/backend/cuda/config.rs (Specialisation::header). Do not edit.\n#pragma once\n",
        );
        h.int("SPH_BLOCK", BLOCK as i64, "threads per block (backend::cuda::config::BLOCK)");
        let _ = writeln!(h.0, "#define SPH_GHOST_BIT {:#x}u // backend::GHOST_BIT", crate::backend::GHOST_BIT);
        for group in groups {
            h.0.push_str(&format!("#define SPH_HAS_{}\n", group_macro(*group)));
            match group {
                Group::Hash => {
                    h.float("SPH_SUPPORT", self.support, "support radius H [m] (SmoothingKernel::support)");
                    h.float("SPH_SUPPORT2", self.support * self.support, "H^2 (CpuSolver::support2)");
                    h.int("SPH_CELL_SPAN", self.cell_span as i64, "cells per support radius (cell_span)");
                    h.float("SPH_CELL", self.cell_size(), "cell edge [m] (Specialisation::cell_size)");
                    h.float("SPH_INV_CELL", 1.0 / self.cell_size(), "1 / cell edge (BlockHash::inv_cell)");
                    h.float("SPH_SEARCH2", self.search_radius2(), "pruning radius^2 (Specialisation::search_radius2)");
                    h.flag("SPH_PERIODIC", self.periodic, "some axis is periodic");
                }
                Group::Kernel => self.kernel_defines(&mut h),
                Group::Material => {
                    h.float("SPH_MASS", self.mass, "fluid particle mass [kg] (Model::mass)");
                    h.float("SPH_REST_DENSITY", self.rest_density, "rho0 [kg/m^3] (Model::rest_density)");
                }
                Group::Boundary => h.flag("SPH_BOUNDARY", self.boundary, "boundary particles exist"),
                Group::Pressure => self.pressure_defines(&mut h),
                Group::PressureForce => {
                    if self.eos.is_some() {
                        match self.pressure_form {
                            PressureForm::SeedSymmetric => {
                                h.flag("SPH_PRESSURE_FORM_SEED_SYMMETRIC", true, "physics::pressure::SeedSymmetric")
                            }
                            PressureForm::Monaghan1992 => {
                                h.flag("SPH_PRESSURE_FORM_MONAGHAN1992", true, "physics::pressure::Monaghan1992")
                            }
                        }
                    }
                }
                Group::Viscosity => self.viscosity_defines(&mut h),
                Group::Gravity => match self.gravity {
                    Some(g) => {
                        h.flag("SPH_GRAVITY", true, "physics::body_force::Gravity");
                        h.float("SPH_GRAVITY_X", g[0], "[m/s^2]");
                        h.float("SPH_GRAVITY_Y", g[1], "[m/s^2]");
                        h.float("SPH_GRAVITY_Z", g[2], "[m/s^2]");
                    }
                    None => h.flag("SPH_GRAVITY", false, "physics::body_force::NoGravity"),
                },
                Group::Guard => {
                    h.float(
                        "SPH_MAX_DENSITY",
                        self.max_density,
                        "guard bound on rho [kg/m^3] (CpuSolver::max_density)",
                    );
                    h.float(
                        "SPH_MAX_SPEED2",
                        self.max_speed2,
                        "guard bound on |v|^2 [m^2/s^2] (CpuSolver::max_speed2)",
                    );
                }
            }
        }
        h.0
    }

    fn kernel_defines(&self, h: &mut Header) {
        match self.kernel {
            KernelSpec::Muller2003 { h: radius, h2, poly6, spiky, r_min } => {
                h.flag("SPH_KERNEL_MULLER2003", true, "physics::kernels::Muller2003");
                h.float("SPH_KERNEL_H", radius, "Muller2003::h");
                h.float("SPH_KERNEL_H2", h2, "Muller2003::h2");
                h.float("SPH_KERNEL_POLY6", poly6, "Muller2003::poly6");
                h.float("SPH_KERNEL_SPIKY", spiky, "Muller2003::spiky");
                h.float("SPH_KERNEL_R_MIN", r_min, "1e-12 h in Muller2003::grad_factor");
            }
            KernelSpec::CubicSpline { inv_h, sigma } => {
                h.flag("SPH_KERNEL_CUBIC_SPLINE", true, "physics::kernels::CubicSpline");
                h.float("SPH_KERNEL_INV_H", inv_h, "CubicSpline::inv_h");
                h.float("SPH_KERNEL_SIGMA", sigma, "CubicSpline::sigma");
            }
            KernelSpec::WendlandC2 { inv_hs, sigma, grad } => {
                h.flag("SPH_KERNEL_WENDLAND_C2", true, "physics::kernels::WendlandC2");
                h.float("SPH_KERNEL_INV_HS", inv_hs, "WendlandC2::inv_hs");
                h.float("SPH_KERNEL_SIGMA", sigma, "WendlandC2::sigma");
                h.float("SPH_KERNEL_GRAD", grad, "WendlandC2::grad");
            }
        }
    }

    fn pressure_defines(&self, h: &mut Header) {
        match self.eos {
            None => h.flag("SPH_PRESSURE", false, "physics::eos::NoPressure"),
            Some(eos) => {
                h.flag("SPH_PRESSURE", true, "pressure forces (rho0: SPH_REST_DENSITY of Group::Material)");
                match eos {
                    EosSpec::Linear { stiffness } => {
                        h.flag("SPH_EOS_LINEAR", true, "physics::eos::Linear");
                        h.float("SPH_EOS_STIFFNESS", stiffness, "Linear::stiffness [m^2/s^2]");
                    }
                    EosSpec::Tait { b, gamma, inv_rest_density } => {
                        h.flag("SPH_EOS_TAIT", true, "physics::eos::Tait");
                        h.float("SPH_EOS_TAIT_B", b, "Tait::b [Pa]");
                        h.float("SPH_EOS_TAIT_GAMMA", gamma, "Tait::gamma");
                        h.float("SPH_EOS_TAIT_INV_REST_DENSITY", inv_rest_density, "Tait::inv_rest_density");
                    }
                }
                h.flag("SPH_EOS_CLAMP_NEGATIVE", self.clamp_negative, "clamp_negative");
            }
        }
    }

    fn viscosity_defines(&self, h: &mut Header) {
        match self.viscosity {
            None => {
                h.flag("SPH_VISCOSITY", false, "physics::viscosity::NoViscosity");
                h.flag("SPH_VISCOSITY_USES_GRAD", false, "NoViscosity::USES_GRAD");
            }
            Some(v) => {
                h.flag("SPH_VISCOSITY", true, "viscous forces");
                match v {
                    ViscositySpec::Muller2003 { mu, lap_h, lap_c } => {
                        h.flag("SPH_VISCOSITY_MULLER2003", true, "physics::viscosity::Muller2003");
                        h.flag("SPH_VISCOSITY_USES_GRAD", false, "Muller2003::USES_GRAD");
                        h.float("SPH_VISCOSITY_MU", mu, "Muller2003::mu [Pa s]");
                        h.float("SPH_VISCOSITY_LAP_H", lap_h, "ViscosityLaplacian::h [m]");
                        h.float("SPH_VISCOSITY_LAP_C", lap_c, "ViscosityLaplacian::c");
                    }
                    ViscositySpec::Artificial { alpha_c_h, eps_h2 } => {
                        h.flag("SPH_VISCOSITY_ARTIFICIAL", true, "physics::viscosity::Artificial");
                        h.flag("SPH_VISCOSITY_USES_GRAD", true, "Artificial::USES_GRAD");
                        h.float("SPH_VISCOSITY_ALPHA_C_H", alpha_c_h, "Artificial::alpha_c_h [m^2/s]");
                        h.float("SPH_VISCOSITY_EPS_H2", eps_h2, "Artificial::eps_h2 [m^2]");
                    }
                }
                h.float("SPH_WALL_FRICTION", self.wall_friction, "Model::wall_friction");
            }
        }
    }
}

fn group_macro(group: Group) -> &'static str {
    match group {
        Group::Hash => "HASH",
        Group::Kernel => "KERNEL",
        Group::Material => "MATERIAL",
        Group::Boundary => "BOUNDARY",
        Group::Pressure => "PRESSURE",
        Group::PressureForce => "PRESSURE_FORCE",
        Group::Viscosity => "VISCOSITY",
        Group::Gravity => "GRAVITY",
        Group::Guard => "GUARD",
    }
}

/// The text of a generated header.
struct Header(String);

impl Header {
    fn float(&mut self, name: &str, value: f32, doc: &str) {
        let _ = writeln!(self.0, "#define {name} ({}) // {doc}", float_literal(value));
    }

    fn int(&mut self, name: &str, value: i64, doc: &str) {
        let _ = writeln!(self.0, "#define {name} {value} // {doc}");
    }

    fn flag(&mut self, name: &str, on: bool, doc: &str) {
        self.int(name, on as i64, doc);
    }
}

/// A CUDA float literal that parses to exactly `x` (the shortest round-trip decimal form).
pub fn float_literal(x: f32) -> String {
    if x.is_nan() {
        "__int_as_float(0x7fc00000)".into()
    } else if x.is_infinite() {
        if x > 0.0 { "__int_as_float(0x7f800000)" } else { "__int_as_float(0xff800000)" }.into()
    } else {
        format!("{x:e}f")
    }
}

/// The equation-of-state choice of a variant, with its clamping and force formulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EosChoice {
    None,
    Linear { clamp: bool, form: PressureForm },
    Tait { clamp: bool, form: PressureForm },
}

impl EosChoice {
    fn clamp(self) -> bool {
        matches!(self, EosChoice::Linear { clamp: true, .. } | EosChoice::Tait { clamp: true, .. })
    }

    fn form(self) -> PressureForm {
        match self {
            EosChoice::None => PressureForm::Monaghan1992,
            EosChoice::Linear { form, .. } | EosChoice::Tait { form, .. } => form,
        }
    }
}

/// The viscosity choice of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ViscosityChoice {
    None,
    Muller2003,
    Artificial,
}

/// The structural choices a specialisation can make (the constants aside).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Variant {
    pub kernel: KernelKind,
    pub eos: EosChoice,
    pub viscosity: ViscosityChoice,
    pub gravity: bool,
    pub periodic: bool,
    pub boundary: bool,
    /// Cells per support radius (one of `CELL_SPANS`).
    pub cell_span: u32,
}

impl Variant {
    /// Every combination: 3 kernels x 9 pressure models (none; linear or tait, clamped or not,
    /// with either force formulation) x 3 viscosities x gravity x periodicity x boundary x 3 cell
    /// spans = 1944.
    pub fn all() -> Vec<Variant> {
        let kernels = [KernelKind::Muller2003, KernelKind::CubicSpline, KernelKind::WendlandC2];
        let mut eos = vec![EosChoice::None];
        for clamp in [false, true] {
            for form in [PressureForm::SeedSymmetric, PressureForm::Monaghan1992] {
                eos.push(EosChoice::Linear { clamp, form });
                eos.push(EosChoice::Tait { clamp, form });
            }
        }
        let viscosity = [ViscosityChoice::None, ViscosityChoice::Muller2003, ViscosityChoice::Artificial];
        let mut out = Vec::new();
        for &kernel in &kernels {
            for &eos in &eos {
                for &viscosity in &viscosity {
                    for gravity in [false, true] {
                        for periodic in [false, true] {
                            for boundary in [false, true] {
                                for cell_span in CELL_SPANS {
                                    out.push(Variant {
                                        kernel,
                                        eos,
                                        viscosity,
                                        gravity,
                                        periodic,
                                        boundary,
                                        cell_span,
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::kernels::{CubicSpline, Muller2003, SmoothingKernel, WendlandC2};

    /// A CPU kernel's (W, grad factor) as a function of r2.
    type CpuKernel = Box<dyn Fn(f32) -> (f32, f32)>;

    fn radii(support: f32) -> Vec<f32> {
        (0..=64).map(|k| (k as f32 / 60.0 * support).powi(2)).collect()
    }

    #[test]
    fn the_default_cell_span_follows_the_kernel_radius_in_spacings() {
        // (kernel radius / spacing, expected span) at spacings 1 cm and 0.37 mm.
        for spacing in [0.01, 3.7e-4] {
            for (radius, span) in [(1.0, 1), (1.74, 1), (1.86, 1), (2.0, 2), (2.6, 2), (3.5, 2), (6.0, 2)] {
                assert_eq!(default_cell_span(radius * spacing, spacing), span, "r = {radius} s at s = {spacing} m");
            }
        }
    }

    #[test]
    fn kernel_constants_match_the_cpu_kernels_bit_for_bit() {
        for support in [0.0174f32, 1.0, 2.6e-3] {
            let pairs: [(KernelSpec, CpuKernel); 3] = [
                (KernelSpec::new(KernelKind::Muller2003, support), {
                    let k = Muller2003::new(support);
                    Box::new(move |r2| (k.w(r2), k.grad_factor(r2)))
                }),
                (KernelSpec::new(KernelKind::CubicSpline, support), {
                    let k = CubicSpline::new(support);
                    Box::new(move |r2| (k.w(r2), k.grad_factor(r2)))
                }),
                (KernelSpec::new(KernelKind::WendlandC2, support), {
                    let k = WendlandC2::new(support);
                    Box::new(move |r2| (k.w(r2), k.grad_factor(r2)))
                }),
            ];
            for (spec, cpu) in &pairs {
                for r2 in radii(support) {
                    let (w, g) = cpu(r2);
                    assert_eq!(spec.w(r2).to_bits(), w.to_bits(), "{spec:?} w({r2})");
                    assert_eq!(spec.grad_factor(r2).to_bits(), g.to_bits(), "{spec:?} grad({r2})");
                }
            }
        }
    }

    #[test]
    fn float_literals_round_trip() {
        for x in [0.0174f32, -9.81, 1000.0, 1.3717421e-3, f32::MIN_POSITIVE, 3.4e38, 1e-45] {
            let lit = float_literal(x);
            let parsed: f32 = lit.trim_end_matches('f').parse().expect("parse");
            assert_eq!(parsed.to_bits(), x.to_bits(), "{lit}");
        }
    }

    #[test]
    fn there_are_1944_variants_and_examples_keep_their_structure() {
        let all = Variant::all();
        assert_eq!(all.len(), 1944);
        for v in all {
            assert_eq!(Specialisation::example(v).variant(), v);
        }
    }

    #[test]
    fn absent_effects_leave_only_their_off_switch() {
        let v = Variant {
            kernel: KernelKind::Muller2003,
            eos: EosChoice::None,
            viscosity: ViscosityChoice::None,
            gravity: false,
            periodic: false,
            boundary: false,
            cell_span: 1,
        };
        let h = Specialisation::example(v).header(&[Group::Pressure, Group::Viscosity, Group::Gravity]);
        assert!(h.contains("#define SPH_PRESSURE 0"));
        assert!(h.contains("#define SPH_VISCOSITY 0"));
        assert!(h.contains("#define SPH_GRAVITY 0"));
        assert!(!h.contains("SPH_EOS_"));
        assert!(!h.contains("SPH_GRAVITY_X"));
    }
}
