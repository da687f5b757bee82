"""The results store: the layout of design.md, written atomically and read
back verified.

Every file is written under a temporary name in its directory and renamed
into place, so a killed run never leaves a half-written file under a final
name. The parts:

- :mod:`~vtxo_validate.store.files`: the column sets and the atomic writers;
- :mod:`~vtxo_validate.store.manifest`: the manifest, its digests and its seal;
- :mod:`~vtxo_validate.store.read`: a finished run read back, every file verified;
- :mod:`~vtxo_validate.store.rundir`: what a run directory may hold, its lock,
  and the output paths no command may write.

The names below are the store's interface; import them from here.
"""

from vtxo_validate.errors import RunError
from vtxo_validate.store.files import (
    CHECK_COLUMNS,
    MODEL_COLUMN,
    RTN_SUMMARY_COLUMNS,
    SUMMARY_COLUMNS,
    TIME_COLUMN,
    TIMESERIES_COLUMNS,
    atomic_open,
    atomic_write_bytes,
    atomic_write_text,
    check_columns,
    csv_writer,
    multi_model,
    now_utc,
    read_csv_rows,
    sha256_hex,
    summary_columns,
    timeseries_table,
    write_case,
    write_csv,
    write_json,
)
from vtxo_validate.store.manifest import (
    DATASET_DIRS,
    LOCK,
    MANIFEST,
    PARTS_DIR,
    SEAL,
    case_thresholds,
    manifest,
    read_manifest,
    write_manifest,
)
from vtxo_validate.store.read import (
    load_result,
    load_run,
    read_case_json,
    read_timeseries,
    read_verified,
    verify_files,
)
from vtxo_validate.store.rundir import (
    check_output_dir,
    check_output_file,
    clear_temporaries,
    foreign_files,
    guard_case_files,
    guard_output,
    prepare_out,
    remove_stale,
    run_lock,
    run_root,
    undo_new_dir,
)

__all__ = ["CHECK_COLUMNS", "DATASET_DIRS", "LOCK", "MANIFEST", "MODEL_COLUMN", "PARTS_DIR", "SEAL",
           "RTN_SUMMARY_COLUMNS", "SUMMARY_COLUMNS", "TIME_COLUMN", "TIMESERIES_COLUMNS", "RunError", "atomic_open",
           "atomic_write_bytes",
           "atomic_write_text", "case_thresholds", "check_columns", "check_output_dir", "check_output_file",
           "clear_temporaries", "csv_writer", "foreign_files", "guard_case_files", "guard_output", "load_result",
           "load_run", "manifest", "multi_model", "now_utc", "prepare_out", "read_case_json", "read_csv_rows",
           "read_manifest", "read_timeseries", "read_verified", "remove_stale", "run_lock", "run_root", "undo_new_dir",
           "sha256_hex", "summary_columns", "timeseries_table", "verify_files", "write_case", "write_csv",
           "write_json", "write_manifest"]
