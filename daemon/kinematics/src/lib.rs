//! teleopd-kinematics
