from failmaker.cli.commands import main

main()
