"""Moving data between humi and other HuMI pipelines: the public HuMI recorder's files and its
offline IK (OpenHLM-project/OpenHLM, ``src/HuMI4OpenHLM``) into humi sessions and motions."""
