//! (filled in by the change that moves the shared code here)
