from orl_cli.cli import main

main()
