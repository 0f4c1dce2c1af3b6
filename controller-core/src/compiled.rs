//! The control step of the firmware's path capacity, compiled in this crate.
//!
//! [`Controller`] is generic in its path capacity, so its step is compiled (and
//! optimised) in the crate that names the capacity: the firmware's, whose code is
//! mostly cold and is optimised for size. [`step_measured`] sends the capacity
//! [`FIRMWARE_PATH_CAPACITY`] to a non-generic copy of [`Controller::step_measured`]
//! compiled here, at this crate's (speed) optimisation level; any other capacity runs
//! the generic one. The same code either way: the same bits.

use core::any::Any;

use crate::controller::{Controller, Output, StepError};
use crate::geometry::Pose;

/// The path capacity of the firmware's controller (`firmware::PATH_CAPACITY`).
pub const FIRMWARE_PATH_CAPACITY: usize = 512;

/// The firmware capacity's [`Controller::step_measured`], compiled here.
#[inline(never)]
fn step_measured_firmware(
    ctl: &mut Controller<FIRMWARE_PATH_CAPACITY>,
    pose: &Pose,
    t_us: u64,
    age_us: u32,
) -> Result<Output, StepError> {
    ctl.step_measured(pose, t_us, age_us)
}

/// [`Controller::step_measured`], through the copy compiled here for
/// [`FIRMWARE_PATH_CAPACITY`].
///
/// # Errors
/// Those of [`Controller::step_measured`].
#[inline(always)]
pub fn step_measured<const N: usize>(
    ctl: &mut Controller<N>,
    pose: &Pose,
    t_us: u64,
    age_us: u32,
) -> Result<Output, StepError> {
    if N == FIRMWARE_PATH_CAPACITY {
        let any: &mut dyn Any = ctl;
        match any.downcast_mut::<Controller<FIRMWARE_PATH_CAPACITY>>() {
            Some(ctl) => step_measured_firmware(ctl, pose, t_us, age_us),
            // Cannot happen: the capacity is the type's.
            None => Err(StepError::NoPath),
        }
    } else {
        ctl.step_measured(pose, t_us, age_us)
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
            assert_eq!(step_measured(&mut here, &pose, t, 0), direct.step_measured(&pose, t, 0));
        }
        // A refused step (time not increasing) both ways.
        assert_eq!(step_measured(&mut here, &pose, 0, 0), direct.step_measured(&pose, 0, 0));
    }

    #[test]
    fn the_same_results_as_the_generic_step() {
        same_steps::<FIRMWARE_PATH_CAPACITY>();
        same_steps::<256>();
    }
}
