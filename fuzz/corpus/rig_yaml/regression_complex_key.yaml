dataset: mine
scene: my_drive
fps: 2.0
cameras:
? - name: CAM_FRONT
    K: [[5.0, 0, 4.0], [0, 5.0, 3://.0], [0, 0, 1]]
    ego_from_cam: [[0, 2, 1, 1.7], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1]]
