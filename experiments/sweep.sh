# Sourced by the recipes (not run). A sweep with failed trials exits 1 once the others are written: the recipe still
# draws and reports those and exits 1 at the end (`exit $status`). Bad input (2), or any other failure, stops the
# recipe at once with that code, before anything is drawn.
status=0
allow_failed_trials() { "$@" || { local s=$?; [ "$s" -eq 1 ] || exit "$s"; status=1; }; }
sweep() { allow_failed_trials ipp sweep "$@"; }  # the ipp command (pip install -e .): works from any folder
