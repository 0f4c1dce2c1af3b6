//! The control step of the firmware's path capacity, compiled in this crate.
//!
//! [`Controller`] is generic in its path capacity, so its step is compiled (and
//! optimised) in the crate that names the capacity: the firmware's, whose code is
//! mostly cold and is optimised for size. [`step_observed`] sends the capacity
//! [`FIRMWARE_PATH_CAPACITY`] to a non-generic copy of [`Controller::step_observed`]
//! compiled here, at this crate's (speed) optimisation level; any other capacity runs
//! the generic one. The same code either way: the same bits.

use core::any::Any;

use crate::controller::{Controller, Output, StepError};
use crate::geometry::Pose;
use crate::incision::IncisionObservation;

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
    fn the_same_results_as_the_generic_step() {
        same_steps::<FIRMWARE_PATH_CAPACITY>();
        same_steps::<256>();
    }
}
