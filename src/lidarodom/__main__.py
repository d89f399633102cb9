from lidarodom.cli import main

main()
