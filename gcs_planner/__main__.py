from gcs_planner.cli import run

run()
