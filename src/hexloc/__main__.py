from hexloc.cli import main

main()
