"""The qualification protocol's words, each written once: plain values, no torch, no SQLite.

Every layer imports them from here (storage/ and models/ import nothing else of ours), so a
quarter, a row or a threshold means the same thing in the database, the training code, the
worker and the UI.
"""
from __future__ import annotations

# A building's captures fall into four seeded quarters at ingest; every row of the table is
# scored on the test quarter, and the qualified rows train on the others.
QUARTERS = (1, 2, 3, 4)
TEST_QUARTER = 4
TEST_SPLIT = f"quarter{TEST_QUARTER}"  # how an evaluation names the split it was scored on

# The rows of the table. GD is the general detector (trained on nothing of the building);
# QD<share> a qualified detector fine-tuned on that percent of the building's captures.
GENERAL_ROW = "GD"
TABLE_ROWS = ("GD", "QD15", "QD25", "QD50", "QD75", "QD100")
SHARES: dict[str, int] = {"QD15": 15, "QD25": 25, "QD50": 50, "QD75": 75, "QD100": 100}
FRACTIONS = tuple(SHARES.values())  # how storage's model rows and the worker's jobs name a row
# The protocol's rows and the quarters each is fine-tuned on. QD100 (all four) is the deployed
# model; it has no honest test set of its own.
TRAINING_QUARTERS: dict[str, tuple[int, ...]] = {
    "QD25": (1,), "QD50": (1, 2), "QD75": (1, 2, 3), "QD100": (1, 2, 3, 4),
}
ROW_ORDER = ("GD", "QD25", "QD50", "QD75", "QD100")  # the paper's table, top to bottom
# Every quarter but the test quarter: what an active order's shares are drawn from, and the part
# of the building they hold (75 %), of which a share is taken.
SHARE_QUARTERS = TRAINING_QUARTERS["QD75"]
TRAINING_SHARE = 100 * len(SHARE_QUARTERS) // len(QUARTERS)

# The orders a building's training captures are labelled in after its test quarter: the
# protocol's quarters 1, 2, 3, or ranked by what the latest model does not know and by map
# coverage; and the qualified rows whose training captures each order picks.
PROTOCOL, ACTIVE = "protocol", "active"
ORDERS = (PROTOCOL, ACTIVE)
ORDERED_ROWS: dict[str, tuple[str, ...]] = {
    PROTOCOL: ("QD25", "QD50", "QD75"),
    ACTIVE: ("QD15", "QD25", "QD50", "QD75"),
}

# Evaluation: the paper's AP (detections under rho_c dropped first) and Pascal VOC's over all
# detections; a detection matches a door at IoU >= IOU; rho_c is the paper's confidence threshold.
PAPER, STANDARD = "paper", "standard"
MODES = (PAPER, STANDARD)
IOU = 0.5
RHO_C = 0.75

# The worker's jobs, most urgent first: suggestions help the technician now, the baseline is
# quick, a qualified row is what the protocol is for; an assist model (suggestions that learn
# the building's labels) waits behind a row, so a row never waits for one queued before it;
# the deployed model last. And the states a job passes through.
JOB_KINDS = ("prelabel", "evaluate", "qualify", "assist", "deploy")
JOB_STATES = ("queued", "running", "done", "failed", "cancelled")
LIVE_STATES = ("queued", "running")
