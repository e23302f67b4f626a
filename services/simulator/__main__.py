from services.simulator.service import main

if __name__ == "__main__":
    main()
