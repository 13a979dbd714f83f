pub mod bench;
pub mod calibrate;
pub mod retarget;
