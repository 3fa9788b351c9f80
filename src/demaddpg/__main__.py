from demaddpg.tools.cli import main

main()
