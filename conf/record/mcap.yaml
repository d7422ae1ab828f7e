mcap: true
rerun: false
