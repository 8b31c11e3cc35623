# Offline data for agent=bc|cql|iql: mouse Episode/Experiment JSON files (.json, .json.gz) or folders of them,
# and/or agent rollouts (*.traj.pt), turned into transitions by replay.offline.build_offline_dataset.
_target_: replay.offline.build_offline_dataset
# paths: null (default) = the two real mouse episodes shipped with micebench (cellworld/data/mice)
