# A block of consecutive EEG samples from one amplifier (or file replay).
std_msgs/Header header        # stamp: time of the first sample in the chunk
uint64 first_sample           # index of the first sample since the stream started
float32 sfreq                 # sampling rate, Hz
string[] ch_names             # channel names, in the order of the data rows
uint32 n_samples              # samples per channel in this chunk
float32[] data                # channel-major (n_channels x n_samples), volts
