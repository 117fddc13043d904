# cspr plant install. Today: the backend image and a one-shot tension-distribution check; the control service,
# the Zenoh router and the job service join with issues #4 and #5.
services:
  cspr-td-check:
    build:
      context: .
      dockerfile: deploy/Dockerfile
    image: cspr/backend:0.1.0
    command: ["td", "--robot", "cogiro", "--pose", "0", "0", "2", "0", "0", "0"]
    environment:
      CSPR_LOG_LEVEL: INFO
    restart: "no"
