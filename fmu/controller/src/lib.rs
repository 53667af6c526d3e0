//! UvmsZmpController FMU binding (to be written).
