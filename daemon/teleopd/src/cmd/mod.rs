pub mod bench;
pub mod calibrate;
pub mod replay;
pub mod retarget;
