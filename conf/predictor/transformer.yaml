name: transformer
checkpoint: null      # null: the checkpoint shipped with the package
threads: 1            # torch threads (1 is steadiest on a shared 2-core machine)
