"""Contact labels from kinematics (height and speed, with hysteresis) or from CSV files."""

from .labels import (
    FOOT_STATES,
    ContactCalibration,
    ContactThresholds,
    calibrate_contacts,
    contact_effectors,
    contact_signals,
    detect_contacts,
    label_contacts,
    read_labels_csv,
    rename_states,
    side_states,
    stance_fraction,
    state_summary,
    write_labels_csv,
)

__all__ = [
    "FOOT_STATES",
    "ContactCalibration",
    "ContactThresholds",
    "calibrate_contacts",
    "contact_effectors",
    "contact_signals",
    "detect_contacts",
    "label_contacts",
    "read_labels_csv",
    "rename_states",
    "side_states",
    "stance_fraction",
    "state_summary",
    "write_labels_csv",
]
