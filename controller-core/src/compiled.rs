//! The control step of the firmware's path capacity, compiled in this crate.
//!
//! [`Controller`] is generic in its path capacity, so its step is compiled (and
//! optimised) in the crate that names the capacity: the firmware's, whose code is
//! mostly cold and is optimised for size. [`step_observed`] sends the capacity
//! [`FIRMWARE_PATH_CAPACITY`] to a non-generic copy of [`Controller::step_observed`]
//! compiled here, at this crate's (speed) optimisation level; any other capacity runs
//! the generic one. The same code either way: the same bits.
//!
//! The path's index of R (`Path::index_origin`, once per load) goes
//! through a copy compiled here as well, for another reason: it is a global search and
//! projection, which the step has compiled here already, so that this copy is little
//! more than two calls of them.

use core::any::Any;

use crate::controller::{Controller, Output, StepError};
use crate::geometry::Pose;
use crate::incision::IncisionObservation;
use crate::path::Path;

/// The path capacity of the firmware's controller (`firmware::PATH_CAPACITY`).
pub const FIRMWARE_PATH_CAPACITY: usize = 512;

/// The firmware capacity's [`Controller::step_observed`], compiled here.
#[inline(never)]
fn step_observed_firmware(
    ctl: &mut Controller<FIRMWARE_PATH_CAPACITY>,
    pose: &Pose,
    t_us: u64,
    age_us: u32,
    incision: Option<&IncisionObservation>,
) -> Result<Output, StepError> {
    ctl.step_observed(pose, t_us, age_us, incision)
}

/// [`Controller::step_observed`], through the copy compiled here for
/// [`FIRMWARE_PATH_CAPACITY`].
///
/// # Errors
/// Those of [`Controller::step_observed`].
#[inline(always)]
pub fn step_observed<const N: usize>(
    ctl: &mut Controller<N>,
    pose: &Pose,
    t_us: u64,
    age_us: u32,
    incision: Option<&IncisionObservation>,
) -> Result<Output, StepError> {
    if N == FIRMWARE_PATH_CAPACITY {
        let any: &mut dyn Any = ctl;
        match any.downcast_mut::<Controller<FIRMWARE_PATH_CAPACITY>>() {
            Some(ctl) => step_observed_firmware(ctl, pose, t_us, age_us, incision),
            // Cannot happen: the capacity is the type's.
            None => Err(StepError::NoPath),
        }
    } else {
        ctl.step_observed(pose, t_us, age_us, incision)
    }
}

/// `Path::index_origin` of the firmware's capacity, compiled here: its global search
/// and projection are calls of the step's (`Path::nearest_in`, `Path::projection_at`),
/// where the firmware's own copy, at "z", held both again (1,524 B; this one 312 B).
#[inline(never)]
fn index_origin_firmware(path: &mut Path<FIRMWARE_PATH_CAPACITY>) {
    path.index_origin_here();
}

/// `Path::index_origin`, through the copy compiled here for [`FIRMWARE_PATH_CAPACITY`].
#[inline(always)]
pub(crate) fn index_origin<const N: usize>(path: &mut Path<N>) {
    if N == FIRMWARE_PATH_CAPACITY {
        let any: &mut dyn Any = path;
        if let Some(path) = any.downcast_mut::<Path<FIRMWARE_PATH_CAPACITY>>() {
            index_origin_firmware(path);
        }
        // (`None` cannot happen: the capacity is the type's.)
    } else {
        path.index_origin_here();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Config, PaperPath};

    fn same_steps<const N: usize>() {
        let path = PaperPath::default().build::<N>().unwrap();
        let mut direct = Controller::new(Config::default(), path).unwrap();
        let mut here = direct.clone();
        let pose = Pose::from_raw([0.37, 0.1, 0.35], [0.0, 1.0, 0.0, 0.0]).unwrap();
        for k in 1..50_u64 {
            let t = k * 100_000;
            assert_eq!(step_observed(&mut here, &pose, t, 0, None), direct.step_measured(&pose, t, 0));
        }
        // A refused step (time not increasing) both ways.
        assert_eq!(step_observed(&mut here, &pose, 0, 0, None), direct.step_measured(&pose, 0, 0));
    }

    #[test]
    fn the_same_index_of_r_as_the_generic_one() {
        // The firmware's capacity goes through `index_origin_firmware`, any other not.
        let points: std::vec::Vec<_> =
            PaperPath::default().build::<FIRMWARE_PATH_CAPACITY>().unwrap().points().collect();
        for shape in [crate::PathShape::Polyline, crate::PathShape::Smooth] {
            let mut here = Path::<FIRMWARE_PATH_CAPACITY>::from_points(&points).unwrap();
            let mut generic = Path::<{ FIRMWARE_PATH_CAPACITY + 1 }>::from_points(&points).unwrap();
            here.reshape(shape);
            generic.reshape(shape);
            let mut next = crate::test_rng::uniform(7);
            for _ in 0..200 {
                let x = nalgebra::Vector3::new(next(), next(), next()) * 2e-3;
                assert_eq!(here.project_from_origin(&x), generic.project_from_origin(&x), "{x}");
                assert_eq!(here.origin_window_certifies(&x), generic.origin_window_certifies(&x), "{x}");
            }
        }
    }

    #[test]
    fn the_same_results_as_the_generic_step() {
        same_steps::<FIRMWARE_PATH_CAPACITY>();
        same_steps::<256>();
    }
}
