//! (transcriptions: to be written)
