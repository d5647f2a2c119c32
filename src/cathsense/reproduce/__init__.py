"""`cathsense reproduce`: the article's checks A–E rerun against the reference simulator."""
