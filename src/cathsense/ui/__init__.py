"""User interfaces: the live browser view (:mod:`cathsense.ui.view`)."""
