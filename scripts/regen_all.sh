#!/bin/sh
# Regenerate the committed PX4 configuration files in mixer/ and px4_params/ (paper vehicle, both gain sets).
# tests/px4/test_generate_golden.py runs the same commands into a temporary folder and fails on any difference.
set -e
cd "$(dirname "$0")/.."
TRICOPTER_GCS="${TRICOPTER_GCS:-tricopter-gcs}"
for gains in paper tuned; do
    "$TRICOPTER_GCS" generate --vehicle paper --gains "$gains" --px4 1.16 --out .
done
