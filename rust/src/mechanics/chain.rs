//! (mechanics: to be written)
