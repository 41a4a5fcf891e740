//! The renderer's test scene: a ball of fluid in a tank with a solid (tests/render.rs, and the
//! GPU-against-CPU images of tests/cuda_parity.rs).

use sph::scene::Scene;

use super::scene;

/// A tank 0.4 m wide with a solid in a corner; the scene's block only satisfies the schema (the
/// tests render their own particles).
pub fn sphere_scene(render: &str) -> Scene {
    scene(&format!(
        r#"
        fluid spacing=0.01
        block {{
            min 0.3 0.3 0
            max 0.35 0.35 0.05
        }}
        boundary {{
            tank {{
                min 0 0 0
                max 0.4 0.4 0.4
                open "z+"
            }}
            solid {{
                min 0.02 0.25 0
                max 0.12 0.35 0.08
            }}
        }}
        effects {{
            gravity 0 0 -9.81
        }}
        time steps=1
        render {render}
        "#
    ))
}

/// A lattice ball of radius 0.1 m around (0.2, 0.2, 0.16), spacing 0.01 m.
pub fn sphere() -> Vec<[f32; 3]> {
    let (s, r, c) = (0.01f32, 0.1f32, [0.2f32, 0.2, 0.16]);
    let n = (2.0 * r / s) as i32;
    let mut out = Vec::new();
    for k in 0..=n {
        for j in 0..=n {
            for i in 0..=n {
                let p = [c[0] - r + i as f32 * s, c[1] - r + j as f32 * s, c[2] - r + k as f32 * s];
                if (0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f32>() <= r * r {
                    out.push(p);
                }
            }
        }
    }
    out
}
