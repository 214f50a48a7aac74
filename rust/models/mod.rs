//! Models of the robot and its sensors: motion ([`Dynamics`]) and
//! observation with the designed information weight ([`InformationModel`]).

pub mod angle;
pub mod dynamics;
pub mod information;
pub mod landmarks;
pub mod light_dark;
pub mod range_bearing;
pub mod unicycle;

pub use dynamics::{Dynamics, LinearDynamics};
pub use information::{gaussian_log_density, information_field, project_psd, InformationModel};
pub use landmarks::{BearingSensor, Landmark, RangeSensor};
pub use light_dark::{DarkExtension, LightDarkSensor};
pub use range_bearing::RangeBearingSensor;
pub use unicycle::UnicycleDynamics;
