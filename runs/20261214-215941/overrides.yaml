/plant:
  ros__parameters: {time_mode: realtime, observers: 1}
/estimator:
  ros__parameters: {time_mode: realtime}
/controller:
  ros__parameters: {time_mode: realtime}
