"""The surrogate's column names: the branch coordinates it adds to a dataset's columns, the
default inputs and targets, and the branch names (plain constants: no torch, no Lightning,
so the prediction side imports them without the training side)."""

# derived columns: 1 on the solid-contact branch, the per-branch arclength fraction (0..1)
# and the landmark-aligned position along the (joined) branch
DERIVED = ("branch_contact", "arclength_frac", "branch_frac")
BRANCH_COORDINATES = DERIVED  # inputs that say where on which branch, not which design
BRANCH_POSITION = ("branch_contact", "branch_frac")  # which branch, where on it
BRANCH_INPUTS = ("lube_nm", "steepness", *BRANCH_POSITION)
DEFAULT_INPUTS = BRANCH_INPUTS
DEFAULT_TARGETS = ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "pitch_urad", "roll_urad")
BRANCHES = ("flying", "contact")
