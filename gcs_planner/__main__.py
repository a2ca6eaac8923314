from gcs_planner.cli import main

main()
