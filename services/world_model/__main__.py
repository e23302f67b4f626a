from services.world_model.service import main

if __name__ == "__main__":
    main()
