//! What is run: the scenario type, the built-in scenarios, scenario files and paths.
//! Built on [`crate::plant`] (a scenario says how the robot and the tracker behave) and
//! on `rcm-host` (which link, what faults); it imports nothing of the closed loop or the
//! analysis.
//!
//! | module | what it holds |
//! |---|---|
//! | [`scenario`] | the scenario type and the built-in scenarios |
//! | [`scenario_file`] | scenario files (TOML): parse with named errors, print |
//! | [`paths`] | line-helix, CSV polyline, smooth curve through waypoints |
//! | [`names`] | the names of methods, path shapes, links and modes, in files and on the command line |

pub mod names;
pub mod paths;
pub mod scenario;
pub mod scenario_file;
