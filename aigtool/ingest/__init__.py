"""ingest: logs in, records out (and records out as logs), one module or package per format.

============================  ======================================================
detect.py                     which reader a file is (``open_log``)
log.py                        the reader shape (LogReader, LogSummary), shared helpers
damage.py                     damaged containers: skip and report, or refuse (--strict)
records.py                    the format-neutral records
order.py                      the order records are applied in (live and offline)
mcapfile.py, mcap_records.py  MCAP reader;  mcap_writer.py its writer
rosbag2.py                    rosbag2 reader;  rosbag2_writer.py its writer
rosbag1.py, rosbag1_records   ROS 1 bag reader;  rosbag1_writer.py its writer
ros/                          ROS messages <-> records (shared by the ROS formats)
serial/, serialcap.py         LAURON serial protocol;  capture reader and writer
writers.py                    ``write_log``: any format
describe.py                   what a log holds (`aigtool info`)
account.py                    how a log's messages became records (build's counts)
============================  ======================================================
"""
