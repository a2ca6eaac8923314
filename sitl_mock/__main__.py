from sitl_mock.cli import main

main()
