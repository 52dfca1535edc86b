from mission_planner.cli import main

main()
