pub mod bench;
pub mod calibrate;
pub mod plot;
pub mod replay;
pub mod retarget;
