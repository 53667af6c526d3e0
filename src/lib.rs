//! uvms_zmp: placeholder
