//! Colour spaces and colour constancy.
