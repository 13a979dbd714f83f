pub mod calibrate;
pub mod retarget;
