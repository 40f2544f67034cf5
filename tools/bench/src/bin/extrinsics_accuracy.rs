//! Monte Carlo of the camera-to-base estimators on simulated sessions.
//!
//! `extrinsics_accuracy [--seeds 20]` prints, per scenario, the RMS and
//! median errors of the paper's method (a), the SE(3) estimate (b) and the
//! fused estimate (d) against the truth, beside the standard deviations (b)
//! and (d) report, all on the same sessions.

use clap::Parser;
use rigcal_math::extrinsics::{joint, paper, transform_error, Extrinsic, JointKind, NoiseModel};
use rigcal_math::synth::{self, nominal_mount_rotation, SessionSpec};
use rigcal_math::Board;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 20)]
    seeds: u64,
}

#[derive(Default)]
struct Acc {
    t: Vec<[f64; 3]>,
    r: Vec<[f64; 3]>,
    sd: Vec<[f64; 6]>,
}

impl Acc {
    fn push(&mut self, e: &Extrinsic, truth: &nalgebra::Isometry3<f64>) {
        let (dt, dr) = transform_error(&e.parent_from_child, truth);
        self.t.push([dt.x, dt.y, dt.z]);
        self.r.push([dr.x, dr.y, dr.z]);
        let s = e.std_dev;
        let g = |v: Option<f64>| v.unwrap_or(f64::NAN);
        self.sd.push([
            g(s.x_mm),
            g(s.y_mm),
            g(s.z_mm),
            g(s.roll_deg),
            g(s.pitch_deg),
            g(s.yaw_deg),
        ]);
    }

    fn print(&self, name: &str) {
        let n = self.t.len() as f64;
        let rms =
            |f: &dyn Fn(usize) -> f64| (0..self.t.len()).map(|i| f(i).powi(2)).sum::<f64>() / n;
        let mut cols = Vec::new();
        for k in 0..3 {
            let e = rms(&|i| self.t[i][k] * 1e3).sqrt();
            let s = (self.sd.iter().map(|s| s[k].powi(2)).sum::<f64>() / n).sqrt();
            cols.push(format!("{:>5} {e:8.3} mm (sd {s:7.3})", ["x", "y", "z"][k]));
        }
        for k in 0..3 {
            let e = rms(&|i| self.r[i][k].to_degrees()).sqrt();
            let s = (self.sd.iter().map(|s| s[3 + k].powi(2)).sum::<f64>() / n).sqrt();
            cols.push(format!(
                "{:>5} {e:8.4} deg (sd {s:7.4})",
                ["roll", "pitch", "yaw"][k]
            ));
        }
        let mut tn: Vec<f64> = self
            .t
            .iter()
            .map(|t| (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() * 1e3)
            .collect();
        tn.sort_by(|a, b| a.total_cmp(b));
        let mut rn: Vec<f64> = self
            .r
            .iter()
            .map(|r| {
                (r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
                    .sqrt()
                    .to_degrees()
            })
            .collect();
        rn.sort_by(|a, b| a.total_cmp(b));
        println!(
            "  {name:6} median |t| err {:8.3} mm, median rot err {:7.4} deg; RMS:",
            tn[tn.len() / 2],
            rn[rn.len() / 2]
        );
        for c in cols {
            println!("           {c}");
        }
    }
}

fn scenario(title: &str, seeds: u64, spec: &SessionSpec) {
    let board = Board::new(9, 6, 0.03).unwrap();
    let (mut a, mut b, mut d) = (Acc::default(), Acc::default(), Acc::default());
    let mut views = 0;
    for seed in 0..seeds {
        let mut rng = synth::rng(10_000 + seed);
        let s = synth::session(&mut rng, spec, &board);
        views += s.views.len();
        let truth = spec.base_from_camera;
        match paper(
            &spec.camera,
            &board,
            &spec.rig,
            &s.views,
            &nominal_mount_rotation(),
            1.0,
        ) {
            Ok(e) => a.push(&e, &truth),
            Err(e) => eprintln!("paper: {e}"),
        }
        for (kind, acc) in [(JointKind::Se3, &mut b), (JointKind::Fused, &mut d)] {
            match joint(kind, &spec.camera, &board, &spec.rig, &s.views, &spec.noise) {
                Ok(e) => acc.push(&e, &truth),
                Err(e) => eprintln!("{kind:?}: {e}"),
            }
        }
    }
    println!(
        "{title} ({seeds} seeds, {:.1} views per session)",
        views as f64 / seeds as f64
    );
    a.print("(a)");
    b.print("(b)");
    d.print("(d)");
}

fn main() {
    let args = Args::parse();
    let base = SessionSpec::paper_like();
    scenario(
        "standard: loc 10 mm / 0.5 deg, 0.3 px, 1% depth",
        args.seeds,
        &base,
    );
    let turns = SessionSpec {
        turns_rad: vec![(-35f64).to_radians(), 35f64.to_radians()],
        ..base.clone()
    };
    scenario("turns +-35 deg, odom 1 mm / 0.05 deg", args.seeds, &turns);
    let good_loc = SessionSpec {
        noise: NoiseModel {
            loc_xy_m: 0.002,
            loc_yaw_rad: 0.1f64.to_radians(),
            ..base.noise
        },
        ..base.clone()
    };
    scenario("localization 2 mm / 0.1 deg", args.seeds, &good_loc);
    let perfect = SessionSpec {
        noise: NoiseModel {
            loc_xy_m: 1e-7,
            loc_yaw_rad: 1e-9,
            ..base.noise
        },
        ..base.clone()
    };
    scenario("perfect localization", args.seeds, &perfect);
    let noise_free = SessionSpec {
        noise: NoiseModel::exact(),
        depth_noise: Some(0.0),
        base_from_camera: nalgebra::Isometry3::from_parts(
            base.base_from_camera.translation,
            nominal_mount_rotation(),
        ),
        ..base.clone()
    };
    scenario("noise-free, aligned mount", 2, &noise_free);
}
